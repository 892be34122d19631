"""A Dask cluster of real processes on this machine: a `dask-scheduler` and `dask-worker`s on
random ports, without dashboards (for the tests and scripts/bench_dask.py)."""
import json
import os
import signal
import subprocess
import tempfile
import time


def stop(process):
    """Kills a program started by start() and all it started (its process group)."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()


class LocalCluster:
    """`workers` dask-worker processes (`threads` threads each; without a nanny unless `nanny`,
    as `dask worker` starts them by default) and their scheduler, with `env` as their environment
    and their output in `log` (a file). Use as a context manager; .address is the scheduler's,
    .workers the worker processes (stop() one to lose it)."""

    def __init__(self, workers, env, log, threads=1, timeout=60, nanny=False):
        self.env, self.log, self.processes = env, log, []
        folder = tempfile.mkdtemp(prefix="tsplinemm-dask-")
        file = os.path.join(folder, "scheduler.json")
        try:
            self._start(["dask-scheduler", "--port", "0", "--no-dashboard", "--scheduler-file", file])
            deadline = time.monotonic() + timeout
            while not (os.path.exists(file) and os.path.getsize(file)):
                if time.monotonic() > deadline or self.processes[0].poll() is not None:
                    raise RuntimeError(f"dask-scheduler did not start (see {log.name})")
                time.sleep(0.1)
            with open(file) as f:
                self.address = json.load(f)["address"]
            self.workers = [self._start(["dask-worker", self.address, "--nthreads", str(threads),
                                         "--no-dashboard", "--nanny" if nanny else "--no-nanny",
                                         "--name", f"w{k}"])
                            for k in range(workers)]
            from distributed import Client

            with Client(self.address, timeout=timeout) as client:
                client.wait_for_workers(workers, timeout=timeout)
        except BaseException:
            self.close()
            raise
        finally:
            if os.path.exists(file):
                os.remove(file)
            os.rmdir(folder)

    def _start(self, args):
        # Its own process group, so that stop() kills what it started too.
        process = subprocess.Popen(args, env=self.env, stdout=self.log, stderr=subprocess.STDOUT,
                                   start_new_session=True)
        self.processes.append(process)
        return process

    def close(self):
        for process in reversed(self.processes):
            stop(process)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
