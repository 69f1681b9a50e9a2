"""Monte-Carlo throughput per device: one process with one or two CPU devices, and two
processes joined by jax.distributed (issue 14, item 5: the scaling story, measured).

    python benchmarks/scaling.py [--n 8192] [--t1 2] [--json benchmarks/results/bench_scaling.json]

Each configuration runs the command a user types, ``fxt montecarlo --preset
paper-case1-damped --box 0.5 --n N --t1 T`` (float64, RK4 at dt = 1e-3; in [-0.5, 0.5]^2
no sample diverges, so every requested sample-step is simulated; the script stops if one
does), in fresh processes:

* 1 process, 1 device: ``XLA_FLAGS=--xla_force_host_platform_device_count=1``;
* 1 process, 2 devices: the CLI's own default on this 2-core machine (one device a core);
* 2 processes, 1 device each: ``fxt --coordinator 127.0.0.1:PORT --num-processes 2
  --process-id I montecarlo ...`` (gloo collectives), each process pinned to its own core.

The time is the driver's own (``seconds`` in summary.json, which includes compiling); each
configuration runs twice and the second run is reported, its programs loaded from the
persistent compilation cache. Throughput is sample-steps per second;
per device divides by the devices used.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(__file__))
from common import table, write_json  # noqa: E402

LAUNCH = "from fxt_jax.cli import console; console()"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _command(args, out) -> list:
    return [
        "montecarlo",
        "--preset",
        "paper-case1-damped",
        "--box",
        "0.5",
        "--n",
        str(args.n),
        "--t1",
        str(args.t1),
        "--out",
        out,
        "--force",
    ]


def _run(procs) -> None:
    outs = [p.communicate(timeout=1800) for p in procs]
    for p, (_, err) in zip(procs, outs):
        if p.returncode != 0:
            sys.exit(f"scaling: a run failed (exit {p.returncode}):\n{err[-2000:]}")


def one_process(args, env, out, devices: int) -> None:
    env = {**env, "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}"}
    cmd = [sys.executable, "-c", LAUNCH, *_command(args, out)]
    _run(
        [subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)]
    )


def two_processes(args, env, out) -> None:
    port, procs = _free_port(), []
    for i in range(2):
        prefix = ["taskset", "-c", str(i)] if _has_taskset() else []
        cmd = [*prefix, sys.executable, "-c", LAUNCH, "--coordinator", f"127.0.0.1:{port}"]
        cmd += ["--num-processes", "2", "--process-id", str(i), *_command(args, out)]
        procs.append(
            subprocess.Popen(
                cmd,
                env={**env, "XLA_FLAGS": "--xla_force_host_platform_device_count=1"},
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
        )
    _run(procs)


def _has_taskset() -> bool:
    return subprocess.run(["which", "taskset"], capture_output=True).returncode == 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=8192)
    ap.add_argument("--t1", type=float, default=2.0)
    ap.add_argument("--json", default="benchmarks/results/bench_scaling.json")
    args = ap.parse_args()
    scratch = tempfile.mkdtemp(prefix="fxt-scaling-")
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "FXT_COMPILATION_CACHE": f"{scratch}/cache"}
    configs = [
        ("1 process, 1 device", lambda out: one_process(args, env, out, 1), 1),
        ("1 process, 2 devices", lambda out: one_process(args, env, out, 2), 2),
        ("2 processes, 1 device each", lambda out: two_processes(args, env, out), 2),
    ]
    records = []
    for name, launch, devices in configs:
        out = os.path.join(scratch, name.replace(" ", "_").replace(",", ""))
        for _ in range(2):  # the second run's programs come from the compilation cache
            launch(out)
        with open(os.path.join(out, "summary.json")) as f:
            run = json.load(f)["fixed-time"]
        steps_per_s = float(run["trajectory_steps_per_second"])
        settled = int(run["counts"]["settled"])
        if int(run["counts"]["diverged"]):
            sys.exit(
                f"scaling: {run['counts']['diverged']} samples diverged; throughput would be wrong"
            )
        records.append(
            {
                "configuration": name,
                "devices": devices,
                "seconds": float(run["seconds"]),
                "steps_per_s": steps_per_s,
                "per_device": steps_per_s / devices,
                "settled": settled,
                "diverged": 0,
            }
        )
        print(f"  {name:28s} {run['seconds']:.2f} s  {steps_per_s:.3g} steps/s", flush=True)
    if len({r["settled"] for r in records}) != 1:
        sys.exit("scaling: the configurations disagree on the number of settled samples")
    print()
    print(
        table(
            [
                [
                    r["configuration"],
                    r["devices"],
                    f"{r['seconds']:.2f}",
                    f"{r['steps_per_s']:.3g}",
                    f"{r['per_device']:.3g}",
                ]
                for r in records
            ],
            ["configuration", "devices", "seconds", "sample-steps/s", "per device"],
        )
    )
    write_json(
        args.json,
        {"benchmark": "scaling", "n": args.n, "t1": args.t1, "box": 0.5, "records": records},
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
