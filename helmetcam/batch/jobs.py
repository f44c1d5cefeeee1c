"""The job list of ``helmetcam batch``: job files, scan globs and sweeps -> checked run command lines.

A job is one ``helmetcam run``; its keys are the ``run`` options by their Python names
(``line_width_mm``, ``step_mm``, ``robot``, ``post``, ``cell``, ``no_report``, ``fill`` for
``--no-fill`` ...), read from the ``run`` subparser itself, so an option added to ``run`` is a job
key at once.  Sources:

* scans: paths or glob patterns (``'scans/*.ply'``); one job per file.
* a TOML file: ``[defaults]`` (keys for every job), ``[sweep]`` (key = "a:b:step", "v1,v2" or a
  list), ``[[job]]`` tables with ``scan`` (a path or a glob, relative to the file), optional ``id``
  and any run keys.
* a CSV file: a header with ``scan``, optional ``id`` and run keys; one job per row; an empty cell
  keeps the default.

Precedence: the file's ``[defaults]`` < run options on the batch command line < the job's own keys
< sweeps (``--sweep`` and ``[sweep]``, a cartesian product over every job).  Every job's command
line is parsed by the ``run`` parser here, before anything runs: a bad key or value is an
``InputError`` naming the job.  Paths become absolute (a cluster's workers get the same paths).
"""

from __future__ import annotations

import argparse
import csv
import difflib
import glob
import itertools
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError

NOT_KEYS = {"help", "json", "quiet", "output", "html", "scan"}   # run options a job may not set
PATH_KEYS = {"cell"}                                            # keys holding a path (besides scan)
MAX_SWEEP_VALUES = 10_000
ALWAYS_SHOWN = ("line_width_mm", "step_mm", "feed_mm_s", "robot", "post")  # parameter columns


@dataclass(frozen=True)
class JobSpec:
    """One job, ready to send to a worker (small, picklable).

    id:      the job's folder name under OUT.
    scan:    absolute path of the scan.
    argv:    the ``run`` options of the job (without the scan and ``-o``), as strings.
    out_dir: absolute path of OUT/<id>.
    params:  the job's effective run options, key -> value (parsed), for the tables.
    swept:   the keys swept in this batch.
    """

    id: str
    scan: str
    argv: tuple[str, ...]
    out_dir: str
    params: dict = field(hash=False, compare=False)
    swept: tuple[str, ...] = ()

    def cost(self) -> float:
        """A rough relative cost, to start the longest jobs first: the scan's size in bytes over
        line width x step (the robot stage, most of a run, grows with the tool path's points)."""
        try:
            size = os.path.getsize(self.scan)
        except OSError:
            return 0.0
        lw, st = self.params.get("line_width_mm"), self.params.get("step_mm")
        return size / max(float(lw or 5.0), 0.1) / max(float(st or 2.0), 0.1)

    def run_argv(self) -> list[str]:
        """The whole ``helmetcam run`` command line of the job (after ``run``)."""
        return [self.scan, "-o", self.out_dir, *self.argv]


def run_parser() -> argparse.ArgumentParser:
    """The ``run`` subparser of the ``helmetcam`` command."""
    from ..cli import build_parser
    for action in build_parser()._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices["run"]
    raise RuntimeError("helmetcam's parser has no `run` command")


def job_keys(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """Job key -> the run option's action (dest names; ``--no-fill`` is ``fill``)."""
    return {a.dest: a for a in parser._actions if a.option_strings and a.dest not in NOT_KEYS}


def _unknown_key(key: str, keys, where: str) -> InputError:
    near = difflib.get_close_matches(key, list(keys), n=1)
    hint = f"did you mean {near[0]!r}? " if near else ""
    return InputError(f"{where}: {key!r} is not a run option; {hint}keys are the `helmetcam run` options "
                      f"by name: {', '.join(sorted(keys))}")


def _normal_key(key: str) -> str:
    return str(key).strip().lstrip("-").replace("-", "_")


def _truth(value, key: str, where: str) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("true", "yes", "1", "on"):
        return True
    if text in ("false", "no", "0", "off"):
        return False
    raise InputError(f"{where}: {key} = {value!r} is not true or false")


def _value_text(value) -> str:
    if isinstance(value, float):
        return f"{value:.12g}"
    return str(value)


def option_argv(params: dict, actions: dict[str, argparse.Action], where: str) -> list[str]:
    """Run options as command-line words: key -> value (str, number or bool)."""
    out = []
    for key, value in params.items():
        a = actions[key]
        flag = a.option_strings[-1] if a.option_strings[-1].startswith("--") else a.option_strings[0]
        if isinstance(a, argparse._StoreTrueAction):
            if _truth(value, key, where):
                out.append(flag)
        elif isinstance(a, argparse._StoreFalseAction):
            if not _truth(value, key, where):
                out.append(flag)
        elif isinstance(value, bool):
            raise InputError(f"{where}: {key} takes a value, not true/false")
        else:
            out += [flag, _value_text(value)]
    return out


# ----------------------------------------------------------------------------- sweeps
def _number(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise InputError(f"{what}: {text!r} is not a finite number")
    return v


def _tidy(v: float):
    v = round(v, 10)
    return int(v) if v == int(v) else v


def sweep_values(spec, key: str) -> list:
    """The values of one sweep: "a:b:step" (a to b inclusive), "v1,v2,..." or a list."""
    what = f"--sweep {key}"
    if isinstance(spec, list):
        values = spec
    elif isinstance(spec, (int, float)) and not isinstance(spec, bool):
        values = [spec]
    else:
        text = str(spec).strip()
        if ":" in text:
            parts = text.split(":")
            if len(parts) != 3 or not all(p.strip() for p in parts):
                raise InputError(f"{what}={text}: a range is START:STOP:STEP, e.g. {key}=3:15:1")
            a, b, step = (_number(p, what) for p in parts)
            if step <= 0:
                raise InputError(f"{what}={text}: the step must be > 0")
            if b < a:
                raise InputError(f"{what}={text}: STOP {b:g} is below START {a:g}; give START:STOP:STEP "
                                 "with STOP >= START")
            n = math.floor((b - a) / step + 1e-9) + 1
            if n > MAX_SWEEP_VALUES:
                raise InputError(f"{what}={text}: {n} values (at most {MAX_SWEEP_VALUES}); use a larger step")
            values = [_tidy(a + i * step) for i in range(n)]
        else:
            values = [v.strip() for v in text.split(",") if v.strip()]
    if not values:
        raise InputError(f"{what} has no values; give {key}=START:STOP:STEP or {key}=V1,V2,...")
    return values


def parse_sweep(text: str, keys) -> tuple[str, list]:
    """``KEY=a:b:step`` or ``KEY=v1,v2`` -> (key, values)."""
    if "=" not in text:
        raise InputError(f"--sweep {text}: give KEY=START:STOP:STEP or KEY=V1,V2,... (e.g. line_width_mm=3:15:1)")
    key, spec = text.split("=", 1)
    key = _normal_key(key)
    if key not in keys:
        raise _unknown_key(key, keys, f"--sweep {text}")
    return key, sweep_values(spec, key)


# ----------------------------------------------------------------------------- sources
@dataclass(frozen=True)
class _Base:
    """A job before sweeps: scan path, explicit id or None, its own keys, its file's defaults."""

    scan: Path
    id: str | None
    keys: dict
    defaults: dict
    where: str


def _has_magic(text: str) -> bool:
    return glob.has_magic(text)


def _expand(pattern: str, base_dir: Path) -> list[Path]:
    """A scan path, or the sorted matches of a glob (relative to base_dir)."""
    p = Path(pattern).expanduser()
    if not p.is_absolute():
        p = base_dir / p
    if _has_magic(pattern):
        return [Path(m) for m in sorted(glob.glob(str(p), recursive=True)) if Path(m).is_file()]
    return [p]


def _check_keys(d: dict, keys, where: str) -> dict:
    out = {}
    for k, v in d.items():
        k = _normal_key(k)
        if k not in keys:
            raise _unknown_key(k, keys, where)
        out[k] = v
    return out


def _paths_relative(d: dict, base_dir: Path) -> dict:
    out = dict(d)
    for k in PATH_KEYS & set(out):
        p = Path(str(out[k])).expanduser()
        out[k] = str(p if p.is_absolute() else (base_dir / p).resolve())
    return out


def _from_toml(path: Path, keys) -> tuple[list[_Base], list[tuple[str, list]]]:
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read the job file ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc}); see README 'Batches' for the job file format") from None
    extra = set(data) - {"defaults", "sweep", "job"}
    if extra:
        raise InputError(f"{path}: unknown table(s) {', '.join(sorted(extra))}; a job file has [defaults], "
                         "[sweep] and [[job]] tables")
    d = path.parent
    defaults = _paths_relative(_check_keys(data.get("defaults", {}), keys, f"{path} [defaults]"), d)
    sweeps = []
    for k, spec in data.get("sweep", {}).items():
        k = _normal_key(k)
        if k not in keys:
            raise _unknown_key(k, keys, f"{path} [sweep]")
        sweeps.append((k, sweep_values(spec, k)))
    jobs = data.get("job", [])
    if not isinstance(jobs, list):
        raise InputError(f"{path}: jobs are [[job]] tables (an array of tables)")
    bases = []
    for i, job in enumerate(jobs):
        where = f"{path} job {i + 1}"
        job = dict(job)
        scan = job.pop("scan", None)
        if not scan:
            raise InputError(f"{where}: no scan; give scan = \"path/to/scan.ply\" (or a glob)")
        jid = job.pop("id", None)
        own = _paths_relative(_check_keys(job, keys, where), d)
        matches = _expand(str(scan), d)
        for m in matches:
            bases.append(_Base(m, str(jid) if jid is not None and len(matches) == 1 else None, own, defaults, where))
    return bases, sweeps


def _from_csv(path: Path, keys) -> list[_Base]:
    try:
        with path.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"{path}: cannot read the job file ({exc})") from None
    if rows and "scan" not in rows[0]:
        raise InputError(f"{path}: the header has no 'scan' column; the first line names the columns: "
                         "scan, id (optional) and run options such as line_width_mm")
    bases = []
    for i, row in enumerate(rows):
        where = f"{path} row {i + 2}"
        if None in row:
            raise InputError(f"{where}: more cells than header columns")
        row = {k.strip(): (v or "").strip() for k, v in row.items()}
        scan = row.pop("scan")
        if not scan:
            raise InputError(f"{where}: empty scan cell")
        jid = row.pop("id", "") or None
        own = _paths_relative(_check_keys({k: v for k, v in row.items() if v != ""}, keys, where), path.parent)
        matches = _expand(scan, path.parent)
        for m in matches:
            bases.append(_Base(m, jid if len(matches) == 1 else None, own, {}, where))
    return bases


# ----------------------------------------------------------------------------- the job list
_SAFE = re.compile(r"[^A-Za-z0-9._=+-]+")


def _safe_id(text: str) -> str:
    s = _SAFE.sub("_", text).strip("._") or "job"
    return s[:120]


def build_jobs(sources: list[str], out_dir: Path, sweeps: list[str] = (), cli_options: dict | None = None,
               cwd: Path | None = None) -> list[JobSpec]:
    """The checked job list of a batch.

    sources: job files (.toml, .csv) and scan paths or globs; sweeps: ``KEY=...`` texts;
    cli_options: run options given on the batch command line (key -> parsed value).
    Raises InputError for an empty list, a bad sweep, an unknown key or a value the run parser
    refuses (naming the job).
    """
    cwd = Path.cwd() if cwd is None else cwd
    parser = run_parser()
    actions = job_keys(parser)
    cli_options = {k: v for k, v in (cli_options or {}).items() if k in actions}
    all_sweeps = [parse_sweep(s, actions) for s in sweeps]
    bases: list[_Base] = []
    for src in sources:
        p = Path(src).expanduser()
        p = p if p.is_absolute() else cwd / p
        if p.suffix.lower() == ".toml" and not _has_magic(src):
            if not p.is_file():
                raise InputError(f"{src}: no such job file")
            b, s = _from_toml(p, actions)
            bases += b
            all_sweeps += s
        elif p.suffix.lower() == ".csv" and not _has_magic(src):
            if not p.is_file():
                raise InputError(f"{src}: no such job file")
            bases += _from_csv(p, actions)
        else:
            bases += [_Base(m, None, {}, {}, src) for m in _expand(src, cwd)]
    if not bases:
        raise InputError(f"no jobs: {' '.join(sources) or 'nothing'} gave no scan; give scan files, a glob that "
                         "matches some, or a job file with [[job]] tables / CSV rows")
    seen_keys = [k for k, _ in all_sweeps]
    dup = {k for k in seen_keys if seen_keys.count(k) > 1}
    if dup:
        raise InputError(f"--sweep {sorted(dup)[0]} is given twice; give all its values in one sweep")
    swept = tuple(seen_keys)
    combos = list(itertools.product(*[v for _, v in all_sweeps])) if all_sweeps else [()]
    jobs, used = [], {}
    shown = set(ALWAYS_SHOWN) | set(cli_options) | set(swept)
    for b in bases:
        shown |= set(b.keys) | set(b.defaults)
    for b in bases:
        for combo in combos:
            params = {**b.defaults, **cli_options, **b.keys, **dict(zip(swept, combo))}
            name = b.id or b.scan.stem
            if combo:
                name += "_" + "_".join(f"{k}={_value_text(v)}" for k, v in zip(swept, combo))
            jid = _safe_id(name)
            if jid in used:
                if b.id is not None and not combo:
                    raise InputError(f"{b.where}: job id {jid!r} is used twice; give each job its own id")
                n = 2
                while f"{jid}-{n}" in used:
                    n += 1
                jid = f"{jid}-{n}"
            where = f"job {jid} ({b.where})"
            argv = option_argv(params, actions, where)
            scan = b.scan.resolve()
            out = (out_dir / jid).resolve()
            try:
                ns = parser.parse_args([str(scan), "-o", str(out), *argv])
            except InputError as exc:
                raise InputError(f"{where}: {exc}") from None
            used[jid] = True
            jobs.append(JobSpec(jid, str(scan), tuple(argv), str(out),
                                {k: getattr(ns, k) for k in actions if k in shown}, swept))
    return jobs
