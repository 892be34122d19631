"""python3 -m tsplinemm_dask: `tsplinemm fit-batch`, or with --sequence `tsplinemm fit-sequence`,
on a Dask cluster (docs/batches.md)."""
import argparse
import json
import sys


def parse(argv):
    p = argparse.ArgumentParser(
        prog="python3 -m tsplinemm_dask",
        description="Fit many scans on a Dask cluster: per scan OUT_DIR/<name>.obj, <name>_neutral.obj, "
                    "<name>.json, and OUT_DIR/batch.json, as tsplinemm fit-batch writes them; a scan that "
                    "fails is reported and skipped. With --sequence: the frames of one person as tsplinemm "
                    "fit-sequence fits and writes them. Paths must be the same on every worker.")
    p.add_argument("--scheduler", required=True, help="The Dask scheduler's address (tcp://HOST:8786)")
    p.add_argument("--model", required=True, help="Model file (.tsmm)")
    p.add_argument("--list", required=True, help="Text file, one scan per line: 'SCAN [LANDMARKS]' (as fit-batch)")
    p.add_argument("--out-dir", required=True, help="Folder for the outputs (created if missing)")
    p.add_argument("--method", help="tsmm-ref | tsmm-su | 3dmm-global | 3dmm-segments (default tsmm-ref)")
    p.add_argument("--up", type=float, nargs=3, help="Scan up axis (x y z) for the landmark-free start")
    p.add_argument("--forward", type=float, nargs=3, help="Scan forward axis (x y z)")
    p.add_argument("--identity-only", action="store_true", help="Fit identity only (neutral scans)")
    p.add_argument("--detail-rounds", type=int, help="Rounds of Algorithm 2")
    p.add_argument("--mirror-weight", type=float, help="Weight of the mirrored targets (0: off)")
    p.add_argument("--names", default="arkit", choices=["arkit", "ict", "capitalised"],
                   help="Names of the reports' expression weights")
    p.add_argument("--options", default="", help="JSON file of fit options by name; the flags above override it")
    p.add_argument("--write-landmarks", action="store_true", help="Also write OUT_DIR/<name>_landmarks.txt")
    p.add_argument("--resume", action="store_true",
                   help="Leave the scans an earlier run with this model and these options left complete in "
                        "OUT_DIR (as fit-batch --resume), and fit the rest")
    p.add_argument("--sequence", action="store_true",
                   help="--list is a sequence (fit-sequence's list or folder of frames): the frames fitted on "
                        "the cluster, joined here into OUT_DIR/neutral.obj, weights.csv, weights.json")
    p.add_argument("--smooth", type=float, default=0.1,
                   help="--sequence: weight on the frame-to-frame change of the expression weights (0: none)")
    p.add_argument("--neutral", default="neutral.obj",
                   help="--sequence: the neutral face's file name in OUT_DIR (.glb: the whole head)")
    p.add_argument("--fps", type=float, default=30.0, help="--sequence: the frames' rate (the CSV's timecodes)")
    p.add_argument("--frames-out", action="store_true", help="--sequence: also write each frame's face")
    p.add_argument("--timeout", type=float, default=30, help="Seconds to wait for the scheduler")
    return p.parse_args(argv)


def flags(a):
    """The options the command line names, by FitOptions name (as fit-batch reads its flags)."""
    out = {}
    if a.method is not None:
        out["method"] = a.method
    for name in ("up", "forward"):
        if getattr(a, name) is not None:
            out.setdefault("alignment", {})[name] = getattr(a, name)
    if a.identity_only:
        out["expressions"] = False
    if a.detail_rounds is not None:
        out["detail_rounds"] = a.detail_rounds
    if a.mirror_weight is not None:
        out.setdefault("targets", {})["mirror_weight"] = a.mirror_weight
    return out


def main(argv=None):
    a = parse(sys.argv[1:] if argv is None else argv)
    try:
        import _tsplinemm
    except ImportError as error:
        sys.exit(f"tsplinemm_dask: error: cannot import the native module _tsplinemm ({error}): "
                 "put the build folder on PYTHONPATH")
    from distributed import Client

    from .batch import check_batch, run_batch
    from .sequence import check_sequence, run_sequence

    if not (a.smooth >= 0 and a.fps > 0):
        print("tsplinemm_dask: error: --smooth must be at least 0 and --fps positive", file=sys.stderr)
        return 2
    try:
        options = _tsplinemm.command_line_options(a.options, flags(a)).to_dict()
        # Bad input is refused before the scheduler is asked (no cluster needed to say so).
        if a.sequence:
            check_sequence(a.model, a.list, a.out_dir, a.neutral, a.frames_out)
        else:
            check_batch(a.model, a.list, a.out_dir, a.write_landmarks)
        with Client(a.scheduler, timeout=a.timeout) as client:
            if a.sequence:
                line = run_sequence(client, a.model, a.list, a.out_dir, options, smooth=a.smooth,
                                    neutral=a.neutral, fps=a.fps, frames_out=a.frames_out, names=a.names)
                print(json.dumps(line, sort_keys=True), flush=True)
                return 0
            summary = run_batch(client, a.model, a.list, a.out_dir, options, method=a.method or "tsmm-ref",
                                names=a.names, write_landmarks=a.write_landmarks, resume=a.resume)
    except (ValueError, OSError) as error:
        print(f"tsplinemm_dask: error: {error}", file=sys.stderr)
        return 2
    return 2 if summary["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
