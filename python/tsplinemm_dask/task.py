"""The task a Dask worker runs for one scan: fit it with the worker's cached Fitter and move its
files into the output folder exactly once per run.

A scan's files are written under a folder of its own inside the run's staging folder, renamed
into the output folder (the report last), and then a marker `<stem>.done` holding the scan's
line is written atomically. A task run again for the same run (its worker was lost after the fit,
or its result was) finds the marker and returns the line without fitting or writing again."""
import ctypes
import json
import os
import shutil
import threading
import uuid

_FITTERS = {}  # (model path, size, mtime) -> Fitter: one model set-up per worker process
_LOCK = threading.Lock()
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)


def keep_heap():
    """Lets glibc keep freed memory for the next fit. Dask's nanny starts each worker with
    MALLOC_TRIM_THRESHOLD_=65536 (distributed.nanny.pre-spawn-environ), which also pins the mmap
    threshold at 128 KB: every large matrix of a fit is then a new mapping whose pages the kernel
    must clear, and fits run slower (docs/batches.md measures it). This trims only past
    512 MB and maps only blocks of 32 MB or more (glibc's own dynamic ceiling). Returns whether
    glibc took both (False on another C library)."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        return bool(libc.mallopt(_M_TRIM_THRESHOLD, 512 << 20) and libc.mallopt(_M_MMAP_THRESHOLD, 32 << 20))
    except (OSError, AttributeError):
        return False


def fitter(model_path):
    """The worker's Fitter of `model_path`, made on first use (a changed file is loaded anew);
    the first one also keeps the worker's heap (keep_heap)."""
    import _tsplinemm

    info = os.stat(model_path)
    key = (os.path.realpath(model_path), info.st_size, info.st_mtime_ns)
    with _LOCK:
        if key not in _FITTERS:
            if not _FITTERS:
                keep_heap()
            _FITTERS[key] = _tsplinemm.Fitter(_tsplinemm.load_model(model_path))
        return _FITTERS[key]


def write_atomically(path, text):
    """`text` into `path` through a temporary file beside it and a rename."""
    temporary = f"{path}.{uuid.uuid4().hex}.tmp"
    with open(temporary, "w") as f:
        f.write(text)
    os.replace(temporary, path)


def fit_scan(job):
    """Fits one scan of a batch; `job` is a dict: model, scan, landmarks ('' for none), stem,
    out_dir (absolute), shown_dir (the output folder as the user gave it, for the report's
    'output'), staging (the run's staging folder), options (a dict of FitOptions by name),
    names, write_landmarks and optionally run_key (the report's: _tsplinemm.batch_run_key).
    Returns the scan's line as fit-batch prints it (without 'scan'), with 'ok' and, on failure,
    'error'."""
    import _tsplinemm

    marker = os.path.join(job["staging"], job["stem"] + ".done")
    if os.path.exists(marker):  # done by an earlier run of this task
        with open(marker) as f:
            return json.load(f)
    names = _tsplinemm.batch_outputs(job["stem"], job["write_landmarks"])
    own = os.path.join(job["staging"], f"{job['stem']}.{uuid.uuid4().hex}")
    os.mkdir(own)
    try:
        staged = [os.path.join(own, name) for name in names]
        line = fitter(job["model"]).fit_files(
            job["scan"], staged[0], landmarks=job["landmarks"], neutral_out=staged[1],
            report=staged[2], landmarks_out=staged[3] if job["write_landmarks"] else "",
            options=job["options"], names=job["names"],
            report_output=os.path.join(job["shown_dir"], names[0]), run_key=job.get("run_key", ""))
        # The report last: a scan whose report is there has all of its files.
        for name in names[:2] + names[3:] + names[2:3]:
            os.replace(os.path.join(own, name), os.path.join(job["out_dir"], name))
        line["ok"] = True
        write_atomically(marker, json.dumps(line))
    except MemoryError:
        line = {"ok": False, "error": "out of memory"}
    except (ValueError, OSError) as error:
        line = {"ok": False, "error": str(error)}
    finally:
        shutil.rmtree(own, ignore_errors=True)
    return line


def fit_frame(job):
    """Fits one frame of a sequence; `job` is a dict: model, scan, landmarks ('' for none),
    options. Returns its FrameFit (the client joins the frames); nothing is written here, so a
    task run again costs time only."""
    return fitter(job["model"]).fit_frame(job["scan"], job["landmarks"], job["options"])
