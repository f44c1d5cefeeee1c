"""A fourth post-processor brand as a separate package: 5-axis style G-code.

Shows the whole plugin API on a small, readable format:

* the class attributes say what the base class must do (units, name rules, point limit);
* ``orientations`` gives the brand's orientation numbers (here the tool axis I, J, K);
* ``move`` writes one motion (its kind, target, speed and blend come together in ``m``); the
  other hooks return the lines around the motions; ``files`` wraps the lines into file texts.

Output (one ``.nc`` file per 50,000 points, the main program calls the parts with M98)::

    %
    O0001 (helmet)
    G21 G90 G94          (mm, absolute, feed per minute)
    (tool: ...) (frame: ...)
    G0 X.. Y.. Z.. I.. J.. K..       the start (a rapid move)
    G1 X.. Y.. Z.. I.. J.. K.. F..   one per path point, F in mm/min when it changes
    M30
    %

Install with ``pip install -e samples/plugin_gcode``; ``helmetcam posts`` then lists ``gcode``.
"""

from __future__ import annotations

from postprocessors.base import PostProcessor, fmt


class GcodePost(PostProcessor):
    name = "gcode"
    controller = "generic 5-axis G-code (ISO 6983, tool vector)"
    file_types = (".nc",)
    length_unit_m = 1e-3                 # mm
    speed_unit_mps = 1e-3 / 60.0         # mm/min
    max_identifier = 16
    max_points_per_file = 50_000
    supports_force = False               # plain G-code has no force control: a job with a contact
                                         # force is refused (exit 2) instead of written without it

    def orientations(self, R):
        return R[:, :, 2]                # the tool axis (z column) as I, J, K

    def program_start(self, main, prep):
        return ["G21 G90 G94", f"(robot {prep.job.robot})"]

    def program_end(self, main, prep):
        return ["M30"]

    def tool(self, main, prep):
        t = prep.job.T_flange_tcp[:3, 3] / self.length_unit_m
        return [f"(tool: TCP at {fmt(t[0], 3)} {fmt(t[1], 3)} {fmt(t[2], 3)} mm in the flange, "
                f"{prep.job.tool_mass_kg:g} kg)"]

    def frame(self, main, prep):
        t = prep.job.T_base_scan[:3, 3] / self.length_unit_m
        return [f"(frame: positions in the scan frame, origin at {fmt(t[0], 3)} {fmt(t[1], 3)} {fmt(t[2], 3)} mm)"]

    def move(self, part, prep, m):
        """G0 for a joint move, G1 for a linear one, with F (mm/min) when the speed changed."""
        f = fmt(m.speed, 1)
        feed = not m.start and self.changed(part, "F", f) and not m.joint
        (x, y, z), (i, j, k) = m.pos, m.ori
        return [f"{'G0' if m.joint else 'G1'} X{fmt(x, 4)} Y{fmt(y, 4)} Z{fmt(z, 4)} "
                f"I{fmt(i, 6)} J{fmt(j, 6)} K{fmt(k, 6)}" + (f" F{f}" if feed else "")]

    def comment(self, text):
        return [f"({text})"]

    def call(self, main, part):
        return [f"M98 P{1 + part.index:04d} ({part.name})"]

    def files(self, part, prep, is_main):
        end = "" if is_main else "M99\n"
        text = f"%\nO{1 + part.index:04d} ({part.name})\n" + "\n".join(part.body) + f"\n{end}%\n"
        return {f"{part.name}.nc": text}

    def main_file(self, main):
        return f"{main.name}.nc"
