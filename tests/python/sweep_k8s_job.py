"""Checks deploy/sweep-job.yaml without a cluster: it is an Indexed Job whose WIPCAR_SHARDS is
its completion count, and its container command, run here once per index with
JOB_COMPLETION_INDEX set (a small sweep through WIPCAR_CASES / WIPCAR_EXTRA, /results in a
temporary directory, the binary under test on PATH), gives shards that `study merge` joins into
exactly what one process writes.

    python tests/python/sweep_k8s_job.py MANIFEST BINARY
"""

import filecmp
import os
import subprocess
import sys
import tempfile

import yaml


def main(manifest, binary):
    with open(manifest) as f:
        job = yaml.safe_load(f)
    assert job["kind"] == "Job" and job["apiVersion"] == "batch/v1", job.get("kind")
    spec = job["spec"]
    assert spec["completionMode"] == "Indexed", spec.get("completionMode")
    container = spec["template"]["spec"]["containers"][0]
    env = {e["name"]: e["value"] for e in container["env"]}
    assert int(env["WIPCAR_SHARDS"]) == spec["completions"], \
        f"WIPCAR_SHARDS {env['WIPCAR_SHARDS']} != completions {spec['completions']}"
    assert container["command"][:2] == ["/bin/sh", "-c"], container["command"]
    script = container["args"][0]
    assert "$JOB_COMPLETION_INDEX" in script
    mount = container["volumeMounts"][0]["mountPath"]

    shards = spec["completions"]
    cases, seed, extra = 20, 3, "--duration 6"
    bindir = os.path.dirname(os.path.abspath(binary))
    with tempfile.TemporaryDirectory() as tmp:
        results = os.path.join(tmp, "results")
        local = script.replace(mount, results)
        for i in range(shards):
            run_env = {**os.environ, **env, "JOB_COMPLETION_INDEX": str(i),
                       "WIPCAR_CASES": str(cases), "WIPCAR_SEED": str(seed),
                       "WIPCAR_EXTRA": extra, "PATH": bindir + os.pathsep + os.environ["PATH"]}
            r = subprocess.run(["/bin/sh", "-c", local], env=run_env, capture_output=True, text=True)
            assert r.returncode == 0, f"index {i}: {r.stderr}"
        sweep = os.path.join(results, env["WIPCAR_SWEEP"])
        shard_dirs = [os.path.join(sweep, "shards", str(i)) for i in range(shards)]
        subprocess.run([binary, "study", "merge", *shard_dirs, "--out", sweep], check=True,
                       capture_output=True)
        one = os.path.join(tmp, "one")
        subprocess.run([binary, "study", "sweep", "--cases", str(cases), "--seed", str(seed),
                        *extra.split(), "--quiet", "--out", one], check=True, capture_output=True)
        for name in ("cases.csv", "summary.json"):
            assert filecmp.cmp(os.path.join(one, name), os.path.join(sweep, name), shallow=False), \
                f"{name}: the Indexed Job's merged shards differ from one process"
    print(f"deploy/sweep-job.yaml: Indexed Job of {shards} pods; its command for every index, "
          f"merged, equals one process ({cases} cases, cases.csv and summary.json byte for byte)")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
