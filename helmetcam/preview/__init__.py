"""Preview and report of a finished run (reads an output folder; light on import).

* ``scene``     read OUT's layers, draw them into meshcat (robot base frame, metres), ``serve``
* ``robotviz``  the robot (pinocchio's meshcat visualizer) animated along trajectory.csv
* ``html``      ``write_static_html``: one self-contained offline page, animation included
* ``window``    an in-memory meshcat window: the recorded command stream and the page
* ``server``    the meshcat server process (localhost, first free port from --port)
* ``report``    ``write_report``: PNG plots beside report.json and OUT/report.html
* ``browser``   headless Chromium screenshots (tests, quick looks)
* ``fixture``   a small exactly known output folder (tests, demos)
"""
