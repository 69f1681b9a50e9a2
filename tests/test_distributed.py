"""Two processes with jax.distributed (gloo collectives on CPU, coordinator on localhost):
the Monte-Carlo splits its samples by process and gathers them, process 0 alone prints and
writes, and the result equals one process's run."""

import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

LAUNCH = "from fxt_jax.cli import console; console()"
BASE = ["montecarlo", "--preset", "paper-case1-damped", "--box", "2.5", "--t1", "2", "--seed", "5"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(tmp_path):
    scratch = tmp_path / "tmp"
    scratch.mkdir(exist_ok=True)
    return {**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": "", "TMPDIR": str(scratch)}


def _two_processes(command, out, env, launch=LAUNCH):
    port = _free_port()
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", launch, "--coordinator", f"127.0.0.1:{port}"]
            + ["--num-processes", "2", "--process-id", str(i), *command, "--out", str(out)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for i in range(2)
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0, err
    return outs


@pytest.mark.parametrize(
    "extra",
    [["--n", "13"], ["--n", "1", "--scenario", "robust-arm"]],
    ids=["13-samples", "one-sample-robust-arm"],
)
def test_two_processes_give_one_processs_result(tmp_path, extra):
    """With --n 1 process 1's share is empty; robust-arm slices per-sample draws and worlds."""
    env = _env(tmp_path)
    multi, single = tmp_path / "multi", tmp_path / "single"
    outs = _two_processes([*BASE, *extra], multi, env)
    assert "wrote" in outs[0][0] and outs[1][0] == ""  # process 0 alone prints and writes
    r = subprocess.run(
        [sys.executable, "-c", LAUNCH, *BASE, *extra, "--out", str(single)],
        capture_output=True,
        text=True,
        env=env,
    )
    assert r.returncode == 0, r.stderr
    a, b = np.load(multi / "samples.npz"), np.load(single / "samples.npz")
    assert sorted(a.files) == sorted(b.files)
    for key in b.files:
        if a[key].dtype.kind in "US":
            assert np.array_equal(a[key], b[key]), key
        else:
            np.testing.assert_allclose(a[key], b[key], rtol=1e-12, atol=0, err_msg=key)
    sa = json.loads((multi / "summary.json").read_text())["fixed-time"]
    sb = json.loads((single / "summary.json").read_text())["fixed-time"]
    assert sa["counts"] == sb["counts"] and len(sa["devices"]) == 2 * len(sb["devices"])
    assert not list((tmp_path / "tmp").iterdir())  # the other process's scratch is gone


# process 1 reaches its writing step only once process 0 has written the whole folder
LATE_PROCESS_1 = """
import os, sys, time
import fxt_jax.io.files as files
check, calls = files.check_output_dir, []
def late(out_dir, *args, **kwargs):
    calls.append(out_dir)
    if len(calls) == 2:  # the first is the up-front check, the second the one when writing
        deadline = time.time() + 120
        while not os.path.exists(os.path.join(out_dir, "summary.json")):
            assert time.time() < deadline, "process 0 never wrote"
            time.sleep(0.1)
    return check(out_dir, *args, **kwargs)
if sys.argv[sys.argv.index("--process-id") + 1] == "1":
    files.check_output_dir = late
from fxt_jax.cli import console; console()
"""


def test_a_process_that_writes_late_does_not_refuse_process_0s_folder(tmp_path):
    """Regression: every process checked the output folder again when writing, so a process
    1 that got there after process 0 had written found it not empty and exited 2."""
    out = tmp_path / "multi"
    outs = _two_processes([*BASE, "--n", "5"], out, _env(tmp_path), launch=LATE_PROCESS_1)
    assert "wrote" in outs[0][0] and outs[1][0] == ""
    assert json.loads((out / "summary.json").read_text())["fixed-time"]["count"] == 5


def test_a_refused_output_folder_stops_both_processes(tmp_path):
    out = tmp_path / "taken"
    out.mkdir()
    (out / "keep.txt").write_text("old")
    port = _free_port()
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", LAUNCH, "--coordinator", f"127.0.0.1:{port}"]
            + ["--num-processes", "2", "--process-id", str(i), *BASE, "--n", "4"]
            + ["--out", str(out)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=_env(tmp_path),
        )
        for i in range(2)
    ]
    codes = [p.wait(timeout=300) for p in procs]
    assert codes == [2, 2] and (out / "keep.txt").read_text() == "old"
