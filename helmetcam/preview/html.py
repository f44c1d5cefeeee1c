"""The static preview page: the whole scene (robot animation included) in one offline HTML file.

``write_static_html(OUT, FILE)`` draws the scene of an output folder into a recording meshcat
window (no server, no browser) and writes ``vis.static_html()`` atomically: the meshcat viewer
script, every layer and the animation, plus a small note of what was drawn and what is missing.
"""

from __future__ import annotations

import html as _html
from pathlib import Path

from ..io import atomic_write_text
from ..progress import QUIET, Progress
from .scene import SceneSummary, _hex, draw_scene, load_output, missing_by_reason, pass_color, say_summary


def note_html(summary: SceneSummary, out_dir: Path) -> str:
    """The overlay text: folder, frame, pass colours, missing layers, how to play the animation."""
    parts = [f"<b>helmetcam</b> {_html.escape(str(out_dir))} &middot; {summary.frame} frame, metres"]
    n_pass = summary.counts.get("passes", 0)
    if n_pass:
        sw = "".join(f'<span class="sw" style="background:#{_hex(pass_color(p)):06x}"></span>pass {p}'
                     for p in range(min(n_pass, 6)))
        more = f" &hellip; ({n_pass} passes)" if n_pass > 6 else ""
        parts.append(f"{sw}{more}; grey lines: transitions")
    if summary.missing:
        items = "; ".join(f"<b>{_html.escape(', '.join(layers))}</b>: {_html.escape(why)}"
                          for layers, why in missing_by_reason(summary.missing))
        parts.append(f"missing: {items}")
    if summary.animation:
        a = summary.animation
        parts.append(f"robot {_html.escape(str(a.get('robot')))}: {a.get('duration_s', 0):.1f} s of motion &mdash; "
                     "Open Controls &rarr; Animations &rarr; play / scrub time")
    parts.append("Open Controls &rarr; Scene &rarr; meshcat: toggle layers")
    return "<br>".join(parts)


def write_static_html(out_dir, html_path, include_robot: bool = True, progress: Progress = QUIET,
                      robot_loader=None, play: bool = False) -> dict:
    """Write the self-contained preview page of ``out_dir`` to ``html_path``.

    play: the robot animation starts when the page opens (else from the viewer's controls).
    Returns the scene summary dict (``layers`` drawn, ``missing`` layer -> reason, counts, camera,
    animation) plus ``html`` (the path written) and ``bytes``.
    Raises InputError when the folder is missing or holds nothing drawable (nothing is written).
    """
    from .window import RecordingWindow, import_meshcat
    meshcat = import_meshcat()
    out = Path(out_dir)
    with progress.stage("preview.load"):
        data = load_output(out, progress=progress)
    window = RecordingWindow(title=f"helmetcam preview: {out.name}")
    vis = meshcat.Visualizer(window=window)
    with progress.stage("preview.draw"):
        summary = draw_scene(vis, data, include_robot=include_robot, progress=progress, robot_loader=robot_loader,
                             play=play)
    window.note_html = note_html(summary, out)
    page = vis.static_html()
    atomic_write_text(html_path, page)
    info = summary.as_dict()
    info.update({"html": str(html_path), "bytes": len(page.encode("utf-8"))})
    say_summary(info, progress)
    return info
