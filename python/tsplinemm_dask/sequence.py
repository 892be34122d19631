"""The client side of a sequence (`--sequence`): one Dask task per frame (each fitted alone by
its worker's Fitter, as fit-sequence fits it), then on the client the join into one identity and
the files, written as `tsplinemm fit-sequence` writes them (the native writer,
`Fitter.join_sequence_files`)."""
import os
import time

from .batch import check_outputs, list_inputs
from .task import fit_frame


def check_sequence(model, listing, out_dir, neutral="neutral.obj", frames_out=False):
    """The entries of a sequence list or folder, after refusing a bad list, a missing model, a
    --neutral with a folder or an output that is an input (ValueError, one line): what can be
    checked before the cluster is asked."""
    import _tsplinemm

    entries = _tsplinemm.read_sequence_list(listing)
    if os.path.dirname(neutral):
        raise ValueError(f"--neutral '{neutral}' is a file name in --out-dir, not a path")
    outputs = _tsplinemm.sequence_outputs(listing, neutral, frames_out)
    inputs = list_inputs(model, listing, entries)
    if os.path.isdir(out_dir):
        check_outputs(outputs, out_dir, inputs)
    return entries


def run_sequence(client, model, listing, out_dir, options, smooth=0.1, neutral="neutral.obj", fps=30.0,
                 frames_out=False, names="arkit"):
    """Fits the frames of `listing` (a sequence list or folder) on the cluster of `client` and
    writes fit-sequence's files into `out_dir`; `options` is a dict of FitOptions by name. Returns
    fit-sequence's line (a dict). A frame that cannot be read or fitted fails the sequence
    (ValueError naming it; no file is written)."""
    import _tsplinemm

    start = time.perf_counter()
    entries = check_sequence(model, listing, out_dir, neutral, frames_out)
    # The workers' working folders are their own: they are given absolute paths.
    jobs = [dict(model=os.path.abspath(model), scan=os.path.abspath(scan),
                 landmarks=os.path.abspath(marks) if marks else "", options=options)
            for scan, marks, _, _ in entries]
    futures = client.map(fit_frame, jobs, pure=False)  # pure=False: two runs are two runs
    frames = []
    try:
        # The client's own model set-up while the workers fit.
        fitter = _tsplinemm.Fitter(_tsplinemm.load_model(model))
        if neutral.lower().endswith(".glb") and fitter.model.head is None:
            raise ValueError(f"the model '{model}' has no head parts for a .glb neutral: rebuild it with build-model")
        for k, future in enumerate(futures):
            try:
                frames.append(future.result())
            except (ValueError, OSError) as error:
                raise ValueError(f"frame {k + 1} ('{entries[k][0]}'): {error}") from None
            except Exception as error:  # the task itself was lost too often (KilledWorker), ...
                raise ValueError(f"frame {k + 1} ('{entries[k][0]}'): the task failed on the cluster: "
                                 f"{error!r}") from None
    finally:
        client.cancel(futures)
    frames_ms = (time.perf_counter() - start) * 1e3
    line = fitter.join_sequence_files(listing, frames, out_dir, options=options, smooth=smooth, neutral=neutral,
                                      fps=fps, frames_out=frames_out, names=names)
    line.update(frames_ms=frames_ms, per_frame_ms=frames_ms / len(frames),
                wall_ms=(time.perf_counter() - start) * 1e3)
    return line
