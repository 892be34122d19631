"""The client side: a fit-batch list mapped over a Dask cluster, one task per scan, the lines
printed as the scans finish and OUT_DIR/batch.json written as fit-batch writes it."""
import json
import os
import shutil
import sys
import time
import uuid

from .task import fit_scan, write_atomically


def check_outputs(names, out_dir, inputs):
    """Refuses, before anything is fitted, an output (`names` in `out_dir`) that is one of the
    inputs ((what, path) pairs: a list in the output folder naming the scans there) or a folder."""
    taken = {os.path.realpath(p): what for what, p in inputs if p}
    for name in names:
        path = os.path.join(out_dir, name)
        if os.path.isdir(path):
            raise ValueError(f"'{path}' is a folder, not a file")
        if os.path.realpath(path) in taken:
            raise ValueError(f"'{path}' is {taken[os.path.realpath(path)]}: it would be overwritten")


def list_inputs(model, listing, entries):
    """The run's inputs as check_outputs takes them, after checking that the model is there."""
    if not os.path.isfile(model):
        raise ValueError(f"cannot read the model '{model}'")
    inputs = [("the --list file", listing), ("the --model file", model)]
    return inputs + [("the scan file", e[0]) for e in entries] + [("the landmark file", e[1]) for e in entries]


def check_batch(model, listing, out_dir, write_landmarks=False):
    """The entries of a fit-batch list, after refusing a bad list, a missing model or an output
    that is an input (ValueError, one line): what can be checked before the cluster is asked."""
    import _tsplinemm

    entries = _tsplinemm.read_batch_list(listing)
    inputs = list_inputs(model, listing, entries)
    if os.path.isdir(out_dir):
        names = [_tsplinemm.BATCH_SUMMARY]
        for _, _, stem in entries:
            names += _tsplinemm.batch_outputs(stem, write_landmarks)
        check_outputs(names, out_dir, inputs)
    return entries


def run_batch(client, model, listing, out_dir, options, method="tsmm-ref", names="arkit",
              write_landmarks=False, resume=False, out=sys.stdout, err=sys.stderr):
    """Fits every scan of `listing` on the cluster of `client` (a distributed.Client) and writes
    fit-batch's files into `out_dir`; `options` is a dict of FitOptions by name (as
    _tsplinemm.command_line_options(...).to_dict() gives it), `method` the summary's method;
    `resume`: as fit-batch --resume, the scans an earlier run of the same model and options left
    complete are not sent to the cluster. Returns the summary (a dict); its 'failed' counts the
    scans that could not be fitted."""
    import _tsplinemm
    from distributed import as_completed

    start = time.perf_counter()
    entries = check_batch(model, listing, out_dir, write_landmarks)
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as error:
        raise ValueError(f"cannot create the output folder '{out_dir}': {error.strerror}") from None
    # The workers' working folders are their own: they are given absolute paths.
    staging = os.path.join(os.path.abspath(out_dir), f".tsplinemm-dask-{uuid.uuid4().hex}")
    os.mkdir(staging)
    run_key = _tsplinemm.batch_run_key(model, options, names)
    results = [None] * len(entries)

    def report(k, line):
        line["scan"] = entries[k][0]
        results[k] = line
        print(json.dumps(line, sort_keys=True), file=out, flush=True)
        if not line["ok"]:
            print(f"tsplinemm: error: {line['scan']}: {line['error']}", file=err)
        elif line.get("doubtful"):
            print(f"tsplinemm: warning: {line['scan']}: the fit may be wrong "
                  f"({'; '.join(line['warnings'])}): give landmarks (--landmarks), or check the scan",
                  file=err)

    to_fit = []
    for k, (scan, marks, stem) in enumerate(entries):
        done = resume and _tsplinemm.batch_resumed_line(scan, marks, stem, out_dir, write_landmarks, run_key)
        if done:
            report(k, done)
        else:
            to_fit.append(k)
    jobs = [dict(model=os.path.abspath(model), scan=os.path.abspath(entries[k][0]),
                 landmarks=os.path.abspath(entries[k][1]) if entries[k][1] else "", stem=entries[k][2],
                 out_dir=os.path.abspath(out_dir), shown_dir=out_dir, staging=staging,
                 options=options, names=names, write_landmarks=write_landmarks, run_key=run_key)
            for k in to_fit]
    try:
        # pure=False: every task its own key (two runs of one list are two runs).
        futures = client.map(fit_scan, jobs, pure=False)
        index = {f.key: k for k, f in zip(to_fit, futures)}
        for future in as_completed(futures):
            try:
                line = future.result()
            except Exception as error:  # the task itself was lost too often (KilledWorker), ...
                line = {"ok": False, "error": f"the task failed on the cluster: {error!r}"}
            report(index[future.key], line)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    failed = sum(not r["ok"] for r in results)
    summary = dict(model=model, method=method, scans=results, fitted=len(results) - failed, failed=failed,
                   doubtful=sum(bool(r.get("doubtful")) for r in results),
                   wall_ms=(time.perf_counter() - start) * 1e3)
    write_atomically(os.path.join(out_dir, _tsplinemm.BATCH_SUMMARY), json.dumps(summary, indent=2, sort_keys=True) + "\n")
    return summary
