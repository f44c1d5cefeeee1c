"""An in-memory meshcat "window": records the command stream and writes the static page.

``meshcat.Visualizer(window=RecordingWindow())`` behaves like a visualizer connected to a
server, but nothing is sent anywhere: every command is kept (``commands``, the lowered dicts,
for tests), and the scene tree is updated the way meshcat's own server does it, so that
``vis.static_html()`` returns a self-contained page (viewer script + scene) that works offline.

The page replays the scene synchronously in tree order (the server's page replays it through
asynchronous ``fetch`` calls), and can carry a small overlay (``note_html``) saying which layers
were drawn and which are missing.
"""

from __future__ import annotations

import base64
import html as _html
from pathlib import Path

_COMMANDS = ("set_object", "set_transform", "set_property", "set_animation", "delete")


def import_meshcat():
    """``import meshcat`` without its pyzmq DeprecationWarning (it imports zmq.eventloop.ioloop)."""
    import warnings
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        import meshcat
    return meshcat


def _scene_tree():
    import_meshcat()
    from meshcat.servers.tree import SceneTree
    return SceneTree()


class RecordingWindow:
    """Stands in for ``meshcat.visualizer.ViewerWindow`` (``send``, ``get_scene``, ``web_url``).

    commands: the lowered command dicts in the order sent (``type``, ``path``, ...).
    note_html: an HTML fragment shown over the viewer in the static page ("" for none).
    title: the page title.
    """

    web_url = None

    def __init__(self, title: str = "helmetcam preview"):
        self.tree = _scene_tree()
        self.commands: list[dict] = []
        self.note_html = ""
        self.title = title

    # -- the ViewerWindow interface used by meshcat.Visualizer
    def send(self, command) -> None:
        import umsgpack
        from meshcat.servers.tree import find_node
        data = command.lower()
        kind = data["type"]
        if kind not in _COMMANDS:
            raise ValueError(f"unsupported meshcat command {kind!r}")
        self.commands.append(data)
        path = [p for p in data["path"].split("/") if p]
        # single-precision floats (animation keys, camera): 0.1 um at 1 m, half the page size
        blob = umsgpack.packb(data, force_float_precision="single")
        if kind == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree = _scene_tree()
            return
        node = find_node(self.tree, path)
        if kind == "set_object":
            node.object = blob
            node.properties = []
        elif kind == "set_transform":
            node.transform = blob
        elif kind == "set_property":
            node.properties.append(blob)
        elif kind == "set_animation":
            node.animation = blob

    def get_scene(self) -> str:
        return static_page(self.scene_blobs(), title=self.title, note_html=self.note_html)

    def get_image(self):  # pinocchio's visualizer probes for it; there is no browser here
        raise RuntimeError("a recording window has no browser to capture an image from")

    def connect_zmq(self):  # pragma: no cover - interface completeness
        pass

    # -- inspection
    def scene_blobs(self) -> list[bytes]:
        """The msgpack blobs that rebuild the current scene, in the server's order."""
        from meshcat.servers.tree import walk
        blobs = []
        for node in walk(self.tree):
            if node.object is not None:
                blobs.append(node.object)
            blobs.extend(node.properties)
            if node.transform is not None:
                blobs.append(node.transform)
            if node.animation is not None:
                blobs.append(node.animation)
        return blobs

    def paths(self, kind: str | None = None) -> list[str]:
        """Paths of the recorded commands (of one ``kind`` when given), in order."""
        return [c["path"] for c in self.commands if kind is None or c["type"] == kind]

    def last(self, kind: str, path: str) -> dict | None:
        """The last recorded command of ``kind`` at ``path`` (None when there is none)."""
        for c in reversed(self.commands):
            if c["type"] == kind and c["path"] == path:
                return c
        return None


def viewer_script() -> str:
    """The meshcat viewer's JavaScript (bundled with the meshcat package, ~0.9 MB)."""
    import meshcat
    p = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
    return p.read_text(encoding="utf-8")


def static_page(blobs: list[bytes], title: str = "helmetcam preview", note_html: str = "") -> str:
    """A self-contained HTML page that shows the scene given as meshcat msgpack ``blobs``."""
    data = ",\n".join('"' + base64.b64encode(b).decode("ascii") + '"' for b in blobs)
    note = f'<div id="helmetcam-note">{note_html}</div>' if note_html else ""
    script = viewer_script().replace("</script", "<\\/script")
    return f"""<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{_html.escape(title)}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#helmetcam-note {{ position: absolute; left: 8px; bottom: 8px; max-width: 46vw; padding: 6px 9px;
  font: 12px/1.35 sans-serif; color: #222; background: rgba(255,255,255,0.82); border-radius: 4px; }}
#helmetcam-note .sw {{ display: inline-block; width: 10px; height: 10px; margin: 0 3px 0 8px; }}
</style></head>
<body>
<div id="meshcat-pane"></div>
{note}
<script>
{script}
</script>
<script>
if (location.hash === "#no-note" && document.getElementById("helmetcam-note")) {{
  document.getElementById("helmetcam-note").style.display = "none";  // a clean view (screenshots)
}}
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var helmetcamScene = [
{data}
];
for (var i = 0; i < helmetcamScene.length; i++) {{
  var s = atob(helmetcamScene[i]);
  var b = new Uint8Array(s.length);
  for (var j = 0; j < s.length; j++) b[j] = s.charCodeAt(j);
  viewer.handle_command_bytearray(b);
}}
</script>
</body>
</html>
"""
