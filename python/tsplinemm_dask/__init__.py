"""Fitting a `tsplinemm fit-batch` list on a Dask cluster (docs/batches.md).

    PYTHONPATH=python:build /usr/bin/python3 -m tsplinemm_dask --scheduler tcp://HOST:8786 \\
        --model out/model.tsmm --list scans.txt --out-dir fits

Each scan is one Dask task; each worker process loads the model once (task.py keeps its
Fitter); every scan's files are those fit-batch writes, named and filled as it names and fills
them (the native writer, `Fitter.fit_files`), and OUT_DIR/batch.json is fit-batch's summary.
"""
