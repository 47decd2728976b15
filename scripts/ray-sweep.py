#!/usr/bin/env python3
"""Run a wipcar Monte-Carlo sweep on a Ray cluster: the shards of
`wipcar-gateway study sweep --shard I/K` as Ray tasks, their files returned to this machine,
then `wipcar-gateway study merge` into what one process would have written (cases.csv byte for
byte).

    python scripts/ray-sweep.py --address HOST:PORT --cases N --seed S --out DIR [--shards K]
                                [--binary PATH] [--controllers a,b] [--fault-rate P]
                                [--duration SECONDS] [--scenario FILE]

Each task needs one CPU and runs the binary found on the worker's PATH (or `--binary`, a path
that must exist on every worker: the same image, or a shared file system). The shards land in
DIR/shards/I/ and the merged sweep in DIR. Errors (an unreachable address, bad numbers, a shard
that failed) are one line on stderr and a non-zero exit; nothing is merged unless every shard
came back.
"""

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile


def fail(msg):
    print(f"ray-sweep: {msg}", file=sys.stderr)
    sys.exit(2)


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--address", required=True,
                   help="the Ray cluster: HOST:PORT of its head (GCS), ray://HOST:PORT (Ray client) or auto")
    p.add_argument("--cases", type=int, required=True)
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--shards", type=int, default=None,
                   help="shards (Ray tasks); default: the cluster's CPUs, at most --cases")
    p.add_argument("--binary", default=None,
                   help="wipcar-gateway on the workers and here (default: found on PATH)")
    p.add_argument("--controllers", default=None)
    p.add_argument("--fault-rate", default=None)
    p.add_argument("--duration", default=None)
    p.add_argument("--scenario", default=None,
                   help="base scenario file (a path that exists on every worker)")
    p.add_argument("--connect-timeout", type=float, default=10.0,
                   help="seconds to wait for the head to answer (default 10)")
    return p.parse_args()


def reachable(address, timeout):
    """Fails with one line unless HOST:PORT accepts a TCP connection (before ray.init, which
    retries an unreachable address for a long time)."""
    if address == "auto":
        return
    hostport = address[len("ray://"):] if address.startswith("ray://") else address
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        fail(f"--address {address}: expected HOST:PORT, ray://HOST:PORT or auto")
    host = host.strip("[]")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as e:
        fail(f"--address {address}: cannot reach the Ray head: {e.strerror or e}")


def sweep_args(a, index, shards):
    args = ["study", "sweep", "--cases", str(a.cases), "--seed", str(a.seed),
            "--shard", f"{index}/{shards}", "--jobs", "1", "--quiet"]
    for flag, value in (("--controllers", a.controllers), ("--fault-rate", a.fault_rate),
                        ("--duration", a.duration), ("--scenario", a.scenario)):
        if value is not None:
            args += [flag, str(value)]
    return args


def main():
    a = parse_args()
    if a.cases < 1:
        fail(f"--cases {a.cases}: must be at least 1")
    if a.shards is not None and not 1 <= a.shards <= a.cases:
        fail(f"--shards {a.shards}: must be from 1 to --cases ({a.cases})")
    # Here (the plan's check and the merge): --binary or this machine's PATH. On the workers:
    # --binary, or each worker's own PATH (looked up in the task).
    binary = a.binary or shutil.which("wipcar-gateway")
    if binary is None:
        fail("wipcar-gateway is not on PATH: give --binary PATH")
    if not os.access(binary, os.X_OK):
        fail(f"--binary {binary}: not an executable file")
    binary = os.path.abspath(binary)
    worker_binary = binary if a.binary else None
    # The plan is checked here first, so that a bad option is one error, not one per task.
    probe = subprocess.run([binary] + sweep_args(a, 0, a.shards or 1) + ["--check"],
                           capture_output=True, text=True)
    if probe.returncode != 0:
        fail(probe.stderr.strip().splitlines()[-1] if probe.stderr.strip() else f"{binary}: exit {probe.returncode}")
    reachable(a.address, a.connect_timeout)

    import ray  # imported late: the checks above need no Ray

    try:
        ray.init(address=a.address, logging_level="ERROR", log_to_driver=False)
    except Exception as e:  # Ray raises ConnectionError, RuntimeError, ... by version
        fail(f"--address {a.address}: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
    cpus = int(ray.cluster_resources().get("CPU", 1))
    shards = a.shards or max(1, min(cpus, a.cases))

    @ray.remote(num_cpus=1, max_retries=2)
    def run_shard(binary, args):
        """One shard on a worker: its cases.csv and summary.json, or its one-line error (never
        an exception: a missing binary or file is an error line like the binary's own)."""
        import os, shutil, socket, subprocess, tempfile
        host = socket.gethostname()
        try:
            exe = binary or shutil.which("wipcar-gateway")
            if exe is None:
                return {"error": f"worker {host}: wipcar-gateway is not on its PATH (give --binary)"}
            with tempfile.TemporaryDirectory(prefix="wipcar-ray-") as d:
                r = subprocess.run([exe] + args + ["--out", d], capture_output=True, text=True)
                if r.returncode != 0:
                    lines = r.stderr.strip().splitlines()
                    return {"error": f"worker {host}: " + (lines[-1] if lines else f"exit {r.returncode}")}
                files = {}
                for name in ("cases.csv", "summary.json"):
                    with open(os.path.join(d, name), "rb") as f:
                        files[name] = f.read()
                return {"files": files}
        except Exception as e:  # OSError from a binary that cannot run, a file not written
            return {"error": f"worker {host}: {type(e).__name__}: {e}"}

    tasks = [run_shard.remote(worker_binary, sweep_args(a, i, shards)) for i in range(shards)]
    try:
        results = ray.get(tasks)
    except Exception as e:  # a worker lost, a task cancelled: Ray's own errors
        first = str(e).strip().splitlines()
        fail(f"a shard's task failed on the cluster: {type(e).__name__}: {first[0] if first else ''}")
    for i, r in enumerate(results):
        if "error" in r:
            fail(f"shard {i}/{shards}: {r['error']}")
    shard_dirs = []
    for i, r in enumerate(results):
        d = os.path.join(a.out, "shards", str(i))
        os.makedirs(d, exist_ok=True)
        for name, data in r["files"].items():
            with open(os.path.join(d, name), "wb") as f:
                f.write(data)
        shard_dirs.append(d)
    merged = subprocess.run([binary, "study", "merge"] + shard_dirs + ["--out", a.out],
                            capture_output=True, text=True)
    if merged.returncode != 0:
        fail(merged.stderr.strip().splitlines()[-1] if merged.stderr.strip() else "merge failed")
    print(f"ray-sweep: {shards} shard(s) on {a.address} ({cpus} CPUs)")
    sys.stdout.write(merged.stdout)


if __name__ == "__main__":
    main()
