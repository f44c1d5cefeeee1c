"""Post-processors: timed tool path -> robot program files (KUKA KRL, ABB RAPID, UR script, plugins).

``base``      the PostJob data and the PostProcessor base class (units, names, blending, splitting, hooks)
``registry``  discovery through the entry-point group ``helmetcam.postprocessors``
``kuka_krl``, ``abb_rapid``, ``ur_script``  the built-in brands
``readers``   readers of the subset of each language the brands write; ``roundtrip`` compares them with the plan
``examples``  a small fixed job for golden files and plugin authors
"""
