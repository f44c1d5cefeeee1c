"""A fourth post-processor brand as a separate package: 5-axis style G-code.

Shows the whole plugin API on a small, readable format:

* the class attributes say what the base class must do (units, name rules, point limit);
* ``orientations`` gives the brand's orientation numbers (here the tool axis I, J, K);
* one hook per kind of instruction returns lines; ``files`` wraps the lines into file texts.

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

    def _xyz_ijk(self, prep, i):
        p, k = prep.pos[i], prep.ori[i]
        return (f"X{fmt(p[0], 4)} Y{fmt(p[1], 4)} Z{fmt(p[2], 4)} "
                f"I{fmt(k[0], 6)} J{fmt(k[1], 6)} K{fmt(k[2], 6)}")

    # one hook per kind of instruction -------------------------------------------------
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

    def speed(self, part, prep, i):
        f = fmt(prep.speed[i], 1)
        part.state["feed"] = f if self.changed(part, "f", f) else None
        return []

    def joint_move(self, part, prep, i):
        return [f"G0 {self._xyz_ijk(prep, i)}"]

    def linear_move(self, part, prep, i):
        feed = part.state.get("feed")
        return [f"G1 {self._xyz_ijk(prep, i)}" + (f" F{feed}" if feed else "")]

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
