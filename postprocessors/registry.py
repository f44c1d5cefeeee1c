"""Discovery of post-processors through the entry-point group ``helmetcam.postprocessors``.

Built-in brands are registered in helmetcam's own pyproject.toml; a third-party package registers
the same way (see samples/plugin_gcode).  Discovery warns loudly (``warnings`` + stderr) on a plugin
that fails to load or on a name registered twice (the first one found is kept).
"""

from __future__ import annotations

import sys
import warnings
from importlib.metadata import entry_points

from helmetcam.errors import InputError

GROUP = "helmetcam.postprocessors"


class PluginWarning(UserWarning):
    """A post-processor plugin could not be loaded, or its name is taken."""


def _warn(msg: str) -> None:
    warnings.warn(msg, PluginWarning, stacklevel=3)
    print(f"warning: {msg}", file=sys.stderr)


def _entry_points() -> list:
    return list(entry_points(group=GROUP))


def available() -> dict:
    """name -> entry point, one per name (duplicates warned about, the first kept)."""
    out: dict = {}
    for ep in _entry_points():
        if ep.name in out:
            if out[ep.name].value != ep.value:
                _warn(f"post-processor name {ep.name!r} is registered twice ({out[ep.name].value} and "
                      f"{ep.value}); using {out[ep.name].value}; rename one of the plugins")
            continue
        out[ep.name] = ep
    return out


def _source(ep) -> str:
    dist = getattr(ep, "dist", None)
    pkg = f"{dist.name} {dist.version}" if dist is not None else "?"
    return f"{pkg} ({ep.value})"


def load_class(name: str):
    """The PostProcessor subclass registered as ``name`` (InputError: unknown name or broken plugin)."""
    eps = available()
    if name not in eps:
        raise InputError(f"unknown post-processor {name!r}; available: {', '.join(sorted(eps)) or 'none'}")
    ep = eps[name]
    try:
        cls = ep.load()
    except Exception as exc:  # noqa: BLE001 - a plugin's import error is named, not a traceback
        raise InputError(f"post-processor {name!r} ({ep.value}) failed to load: {type(exc).__name__}: {exc}; "
                         "fix or uninstall the plugin") from exc
    from .base import PostProcessor
    if not (isinstance(cls, type) and issubclass(cls, PostProcessor)):
        raise InputError(f"post-processor {name!r} ({ep.value}) is not a subclass of "
                         "postprocessors.base.PostProcessor; fix the plugin")
    return cls


def load(name: str):
    """A ready PostProcessor instance for ``name``."""
    cls = load_class(name)
    try:
        post = cls()
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"post-processor {name!r} failed to start: {type(exc).__name__}: {exc}") from exc
    if not getattr(post, "name", None):
        post.name = name
    return post


def describe_all() -> list[dict]:
    """[{name, controller, file_types, force, source}] for every registered post-processor that loads
    (``force``: it writes force-controlled programs, ``supports_force``)."""
    out = []
    for name, ep in sorted(available().items()):
        try:
            cls = ep.load()
        except Exception as exc:  # noqa: BLE001
            _warn(f"post-processor {name!r} ({ep.value}) failed to load: {type(exc).__name__}: {exc}")
            continue
        desc = cls.describe() if hasattr(cls, "describe") else {}
        out.append({"name": name, "controller": desc.get("controller", getattr(cls, "controller", "")),
                    "file_types": list(desc.get("file_types", getattr(cls, "file_types", ()))),
                    "force": bool(getattr(cls, "supports_force", False)), "source": _source(ep)})
    return out
