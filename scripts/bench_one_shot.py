#!/usr/bin/env python3
"""Times one-shot `tsplinemm fit` calls (model load, set-up and one fit in a fresh process) of the
MeshMonk demo scan and prints JSON: per variant the best and median wall time and the median
CPU time (user + system) of --runs calls, the variants taking turns so that they share the
machine's state.

A variant is `label` or `label:KEY=VALUE,...`: BIN= another build's `tsplinemm` (e.g. an older
commit's, to compare builds), MODEL= the model file that build reads, and any other KEY an
environment variable of the call (e.g. TSPLINEMM_HUGEPAGES=0). --pause waits before every call:
a call after the machine has been idle ("cold") can cost more than calls back to back, since on
a virtual machine the pages the process touches first may have to be backed by the host again
(docs/benchmarks.md).

--other 'LABEL=COMMAND' times another program's one-shot run in the same turns (e.g. another
registration tool on the same scan), so that a ratio compares runs that share the machine's
state; COMMAND is split as a shell would split it and must exit 0.

    /usr/bin/python3 scripts/bench_one_shot.py --runs 10 --pause 4 \\
        --variant huge-pages --variant small-pages:TSPLINEMM_HUGEPAGES=0
"""
import argparse
import json
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "fit"))
import data_paths  # noqa: E402
BUILD = data_paths.BUILD_DIR
SCANS = data_paths.SCAN_DIR


def parse_variant(spec, model):
    """'label:KEY=VALUE,...' -> (label, binary, model, environment)."""
    label, _, settings = spec.partition(":")
    binary, env = str(BUILD / "tsplinemm"), dict(os.environ)
    for setting in filter(None, settings.split(",")):
        key, equals, value = setting.partition("=")
        if not equals:
            sys.exit(f"bench_one_shot.py: '{setting}' in --variant '{spec}' is not KEY=VALUE")
        if key == "BIN":
            binary = value
        elif key == "MODEL":
            model = value
        else:
            env[key] = value
    return label, binary, model, env


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(REPO / "out" / "model.tsmm"))
    ap.add_argument("--scan", default=str(SCANS / "DemoFace_10K.obj"))
    ap.add_argument("--landmarks", default=str(REPO / "out" / "meshmonk" / "landmarks.txt"),
                    help="the scan's landmarks (scripts/demo.py writes the MeshMonk scan's five)")
    ap.add_argument("--variant", action="append", help="label[:KEY=VALUE,...] (repeatable)")
    ap.add_argument("--other", action="append", default=[],
                    help="LABEL=COMMAND: another program timed in the same turns (repeatable)")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--pause", type=float, default=0.0, help="seconds idle before each call")
    args = ap.parse_args()
    if args.runs < 1 or args.pause < 0:
        sys.exit("bench_one_shot.py: --runs must be at least 1 and --pause at least 0")
    variants = [parse_variant(v, args.model) for v in (args.variant or ["default"])]
    others = []
    for spec in args.other:
        label, equals, command = spec.partition("=")
        if not equals or not label or not shlex.split(command):
            sys.exit(f"bench_one_shot.py: --other '{spec}' is not LABEL=COMMAND")
        others.append((label, shlex.split(command)))
    labels = [v[0] for v in variants] + [o[0] for o in others]
    if len(set(labels)) != len(labels):
        sys.exit(f"bench_one_shot.py: each --variant needs a label of its own (got {', '.join(labels)})")
    for label, binary, model, _ in variants:
        for path, what in ((binary, "build"), (model, "model"), (args.scan, "scan"), (args.landmarks, "landmarks")):
            if not Path(path).is_file():
                sys.exit(f"bench_one_shot.py: no {what} at {path} (variant '{label}')")
    wall = {label: [] for label in labels}
    cpu = {label: [] for label in labels}
    with tempfile.TemporaryDirectory(prefix="tsplinemm_one_shot_") as tmp:
        calls = [(label, [binary, "fit", "--model", model, "--scan", args.scan, "--landmarks",
                          args.landmarks, "--out", str(Path(tmp) / "fit.obj")], env)
                 for label, binary, model, env in variants]
        calls += [(label, command, dict(os.environ)) for label, command in others]
        for _ in range(args.runs):
            for label, command, env in calls:
                time.sleep(args.pause)
                before, start = os.times(), time.perf_counter()
                try:
                    run = subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                         text=True, env=env)
                except OSError as error:
                    sys.exit(f"bench_one_shot.py: variant '{label}' could not start: {error}")
                wall[label].append(time.perf_counter() - start)
                after = os.times()
                if run.returncode != 0:
                    last = (run.stderr.strip().splitlines() or [f"exit code {run.returncode}"])[-1]
                    sys.exit(f"bench_one_shot.py: variant '{label}' failed: {last}")
                cpu[label].append(after.children_user + after.children_system
                                  - before.children_user - before.children_system)
    result = {"runs": args.runs, "pause_s": args.pause, "load_average": round(os.getloadavg()[0], 2),
              "variants": {label: {"wall_best_s": round(min(wall[label]), 3),
                                   "wall_median_s": round(statistics.median(wall[label]), 3),
                                   "cpu_median_s": round(statistics.median(cpu[label]), 3)}
                           for label in labels}}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
