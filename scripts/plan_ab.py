"""Interleaved A/B of ``bench plan``'s planning time between two source trees, plan by plan.

usage: python scripts/plan_ab.py OLD_TREE NEW_TREE ROUNDS K [OUT.jsonl]
Two planner processes run side by side, one with each tree first on PYTHONPATH (this script in
``--serve`` mode).  Per round and bench shape (bspline, default options, 220 x 660 meshes, as
``bench plan``), both prepare the shape and plan it once untimed, then plan it K times each,
alternately (old, new, new, old, ...), so that the two plans of a pair run within a fraction of a
second of each other under the same load.  Printed per round: the sums over the shapes of the
median plan times (wall and CPU, the worker's included), the median paired ratio of the round and
the load average; at the end, the median ratio new/old of all pairs (and quartiles), the median
paired difference and the CPU ratio.  The environment is passed on (HELMETCAM_PLAN_PROCESSES=1
compares the one-process planners).  On a shared host only paired, interleaved plans compare fairly.
"""
import json
import os
import statistics
import subprocess
import sys

SHAPES = ("hemisphere", "m1", "pasgt", "stahlhelm")


def serve() -> None:
    """The planner side: lines "prep NAME", "plan", "quit" on stdin; one JSON line per answer."""
    import helmetcam.plan as hp
    from helmetcam.plan.options import PlanOptions
    from helmetcam.shapes import true_surface
    opts = PlanOptions()
    ctx = surf = run = None
    for line in sys.stdin:
        cmd = line.split()
        if cmd[0] == "prep":
            if ctx is not None:
                ctx.close()
            V, F = true_surface(cmd[1]).mesh(220, 660)
            surf = hp.make_surface(None, (V, F), opts, None)
            if hasattr(hp, "prepare_planner"):
                ctx = hp.prepare_planner(surf, opts)
                run = ctx.plan
            else:                                   # (a tree before PlanContext: make_surface prepared it)
                run = lambda o, s=surf: hp.plan(s, o)      # noqa: E731
            run(opts)
            print(json.dumps({"ok": cmd[1]}), flush=True)
        elif cmd[0] == "plan":
            s = run(opts).summary
            print(json.dumps({"t": s["planning_time_s"], "c": s["planning_cpu_s"]}), flush=True)
        else:
            break
    if ctx is not None:
        ctx.close()


class Planner:
    def __init__(self, tree: str):
        env = dict(os.environ, PYTHONPATH=tree)
        self.p = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--serve"], env=env, text=True,
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE)

    def ask(self, line: str) -> dict:
        self.p.stdin.write(line + "\n")
        self.p.stdin.flush()
        return json.loads(self.p.stdout.readline())

    def close(self) -> None:
        self.p.stdin.write("quit\n")
        self.p.stdin.close()
        self.p.wait()


def main(old: str, new: str, rounds: int, K: int, path: str | None) -> None:
    arms = {"old": Planner(old), "new": Planner(new)}
    ratios, diffs, cpu = [], [], {"old": [], "new": []}
    try:
        for r in range(rounds):
            rec = {"round": r, "times": {}}
            for name in SHAPES:
                for a in arms.values():
                    a.ask(f"prep {name}")
                res = {"old": [], "new": []}
                for k in range(K):
                    for label in (("old", "new") if (k + r) % 2 == 0 else ("new", "old")):
                        res[label].append(arms[label].ask("plan"))
                rec["times"][name] = res
            load = os.getloadavg()[0]
            rec["load"] = load
            pair_r = [b["t"] / a["t"] for v in rec["times"].values() for a, b in zip(v["old"], v["new"])]
            ratios += pair_r
            diffs += [b["t"] - a["t"] for v in rec["times"].values() for a, b in zip(v["old"], v["new"])]
            s = {lab: sum(statistics.median(x["t"] for x in v[lab]) for v in rec["times"].values()) for lab in arms}
            c = {lab: sum(statistics.median(x["c"] for x in v[lab]) for v in rec["times"].values()) for lab in arms}
            for lab in arms:
                cpu[lab].append(c[lab])
            print(f"round {r}: sum of medians old {s['old']:.4f} s new {s['new']:.4f} s (cpu old {c['old']:.4f} "
                  f"new {c['new']:.4f}); median pair ratio {statistics.median(pair_r):.3f}; load {load:.2f}",
                  flush=True)
            if path:
                with open(path, "a") as f:
                    f.write(json.dumps(rec) + "\n")
    finally:
        for a in arms.values():
            a.close()
    q = statistics.quantiles(ratios, n=4)
    print(f"{len(ratios)} pairs in {rounds} rounds: ratio new/old median {statistics.median(ratios):.3f} "
          f"(quartiles {q[0]:.3f}..{q[2]:.3f}), paired difference median {statistics.median(diffs) * 1e3:+.2f} ms; "
          f"cpu sums old {statistics.median(cpu['old']):.4f} new {statistics.median(cpu['new']):.4f} s (median of rounds)")


if __name__ == "__main__":
    if sys.argv[1] == "--serve":
        serve()
    else:
        main(sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5] if len(sys.argv) > 5 else None)
