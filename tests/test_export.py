"""fxt export: the numpy Controller and the C header reproduce the JAX sampled-data loop.

Fast tier: the numpy Controller against the JAX loop (replayed measurements and closed with
the plant), the header's text, the golden file, and the command line's refusals. Slow tier
(tests/conftest.py SLOW): everything that compiles C -- the CLI export + check that CI runs,
the C controller closed with the plant for every controller kind, gcc/clang warning-free
compiles, two prefixes in one program, and the header driven by ``fxt simulate``'s states.
"""

import json
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from fxt_jax.cli import main
from fxt_jax.errors import InputError
from fxt_jax.export import Controller, c_code, golden
from fxt_jax.export.closed_loop import close_loop
from fxt_jax.export.rig import Rig, rig_of
from fxt_jax.export.writer import write_export
from fxt_jax.params import presets
from fxt_jax.sim.options import SimOptions

TC = 0.01
M = 10  # periods of dt = 1e-3
SHORT = SimOptions(t1=5.0)


def run_cli(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def replay(controller, y, runs=None):
    """Controls and states (before each step) of ``controller`` fed the measurements ``y``."""
    runs = np.zeros(len(y), int) if runs is None else runs
    us, states, flags = [], [], []
    for j in range(len(y)):
        if j == 0 or runs[j] != runs[j - 1]:
            controller.reset(y[j])
        states.append(controller.state)
        us.append(controller.step(y[j]))
        flags.append(controller.saturated)
    return np.asarray(us), states, np.asarray(flags)


def max_norm_rel(a, b) -> float:
    """||a - b||_inf / ||b||_inf, the measure of the export's test program."""
    return float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))


@pytest.fixture(scope="module")
def saturating():
    """tuned-case1 from x0 = [2, -2] with |u| <= 5: it saturates from the first periods."""
    p = presets.get("tuned-case1").replace(x0=np.array([2.0, -2.0]))
    (run,) = golden.golden_runs(p, TC, u_max=5.0, options=SHORT)
    traj, m = golden.sampled_run(p, TC, 5.0, options=SHORT)
    return p, run, traj


def test_numpy_controller_replays_the_jax_sampled_loop_to_1e12(saturating):
    p, run, _ = saturating
    assert m_saturated(run) and run.summary["status"] == "settled"
    us, states, flags = replay(Controller(p, TC, u_max=5.0), run.y)
    peak = np.max(np.abs(run.u))
    np.testing.assert_allclose(us, run.u, rtol=1e-12, atol=1e-12 * peak)
    np.testing.assert_array_equal(flags, run.saturated)
    for name in ("psi_hat", "phi", "chi_hat"):
        got = np.asarray([getattr(s, name) for s in states])
        want = getattr(run, name)
        # Psi_hat_1 integrates the small difference y - phi: a few more ulps than u
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12 * np.max(np.abs(want)))
    norms = np.asarray([[np.linalg.norm(t) for t in s.theta_hat] for s in states])
    np.testing.assert_allclose(norms, run.theta_norm, rtol=1e-10, atol=1e-14)
    f32, _, _ = replay(Controller(p, TC, u_max=5.0, dtype=np.float32), run.y)
    assert max_norm_rel(f32, run.u) < 1e-4


def m_saturated(run) -> bool:
    """The run saturates in its first 20 periods."""
    return bool(run.saturated[:20].any())


def test_numpy_controller_closed_with_the_plant_reproduces_the_run(saturating):
    p, run, traj = saturating
    loop = close_loop(Controller(p, TC, u_max=5.0), p, TC, SHORT)
    assert loop.status == run.summary["status"]
    assert abs(loop.settling_time - run.summary["settling_time"]) <= TC
    np.testing.assert_allclose(loop.x, np.asarray(traj.x), rtol=0, atol=1e-9)
    assert max_norm_rel(loop.u, np.asarray(traj.u)) < 1e-9


def test_golden_file_round_trips_every_float64(saturating, tmp_path):
    _, run, _ = saturating
    path = tmp_path / "golden.txt"
    path.write_text(golden.to_text([run, run._replace(label="again")], ["a header line"]))
    back = golden.read_text(path)
    assert len(back["t"]) == 2 * len(run.t) and set(back["run"]) == {0, 1}
    for name in ("t", "y", "u", "saturated", "psi_hat", "phi", "chi_hat", "theta_norm"):
        np.testing.assert_array_equal(back[name][: len(run.t)], getattr(run, name))


@pytest.mark.parametrize("controller", ["fixed-time", "finite-time"])
def test_header_is_plain_c99_and_the_prefix_renames_every_symbol(controller):
    p = presets.get("chain3").replace(controller=controller, rules="grid")
    text = c_code.header(p, TC, u_max=20.0, prefix="arm", source="/tmp/fxt_set.json")
    assert re.findall(r"#include\s*\S+", text) == ["#include <math.h>"]
    for word in ("malloc", "free(", "printf", "FILE", "extern"):
        assert word not in text, word
    # no globals: every object with static storage is inside a function (indented)
    assert all(line.startswith("    ") for line in text.splitlines() if "static const" in line)
    code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    assert not re.search(r"\bfxt_|\bFXT_", code), "a symbol kept the default prefix"
    assert "arm_step(" in code and "ARM_N 3" in code and "ARM_GRID_RULES 1" in code
    assert f"ARM_FIXED_TIME {int(controller == 'fixed-time')}" in code
    assert "/tmp/fxt_set.json" in text  # a value is never renamed
    with pytest.raises(Exception, match="prefix"):
        c_code.header(p, TC, prefix="9lives")


def c_symbols(text: str) -> set:
    """The macros, functions and types a generated C file defines."""
    code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    found = set(re.findall(r"#define\s+(\w+)", code))
    found |= set(re.findall(r"^static inline [\w ]+?\**\b(\w+)\(", code, flags=re.M))
    return found | set(re.findall(r"\b(?:struct|}) (\w+)\b", code))


def test_two_prefixes_never_share_a_symbol():
    """prefix_ + an API name or prefix__ + an internal one: ``a`` beside ``a_mu`` (whose
    A_MU_PSI was ``a``'s leakage constant once), ``a_u`` (A_U_MAX) and every prefix that an
    API name of ``a`` extends to."""
    from fxt_jax.export.c_text import PUBLIC_NAMES

    sets = [presets.get("tuned-case1"), presets.get("pid"), presets.get("sta")]
    for p in sets:
        mine = c_symbols(c_code.header(p, TC, u_max=5.0, prefix="a"))
        for name in mine:  # every symbol is public (one _) or internal (__)
            rest = name[2:]
            assert name[:2].lower() == "a_" and (rest in PUBLIC_NAMES or rest[0] == "_"), name
        others = {"a_mu", "a_mu_psi"} | {
            f"a_{name.split('_')[0].lower()}" for name in PUBLIC_NAMES if "_" in name
        }
        for other in sorted(others):
            theirs = c_symbols(c_code.header(p, TC, u_max=5.0, prefix=other))
            assert not mine & theirs, (other, mine & theirs)
    for bad in ("a__mu", "a_", "_a", "A", "a" * 33):
        with pytest.raises(InputError, match="prefix"):
            c_code.check_prefix(bad)


def _fake_export(folder, periods=(6, 4), delay=0):
    """An export folder without C files: export.json and a golden.txt of two short runs
    (made-up numbers, in the paper law's columns; with a delay, u_acting is u delayed), as
    consistent as fxt export writes them."""
    folder.mkdir()
    runs = []
    for k, count in enumerate(periods):
        t = np.arange(count) * TC
        state = {"psi_hat": np.ones((count, 2)), "phi": np.ones((count, 2))}
        state |= {"chi_hat": np.full(count, 0.04), "theta_norm": np.zeros((count, 2))}
        u = np.sin(t + k)
        runs.append(
            golden.GoldenRun(
                label="x0",
                x0=np.array([0.5, -1.5]),
                t=t,
                y=np.stack([np.cos(t), -np.sin(t)], 1),
                u=u,
                saturated=np.arange(count) == 1,
                state=state,
                summary={"status": "settled", "settling_time": 1.0, "peak_u": 1.0},
                u_acting=np.concatenate([np.zeros(delay), u[: count - delay]]) if delay else None,
            )
        )
    files = {"header": "fxt_controller.h", "golden": "golden.txt", "test": "t.c", "timing": "x.c"}
    manifest = {
        "prefix": "fxt",
        "real": "double",
        "n": 2,
        "rules": [5, 5],
        "controller": "fixed-time",
        "control_period": TC,
        "u_max": 20.0,
        "files": files,
        "state_columns": golden.state_columns(runs[0].state),
        "runs": [{"periods": count, "saturated_periods": 1} for count in periods],
        "rig": Rig(delay).as_dict(),
    }
    (folder / "export.json").write_text(json.dumps(manifest))
    (folder / "golden.txt").write_text(golden.to_text(runs))
    return str(folder)


def test_check_refuses_an_edited_manifest_naming_the_field(tmp_path, capsys):
    edits = {
        '"files.golden": missing': lambda m: m["files"].pop("golden"),
        '"prefix": 7 is not a symbol prefix': lambda m: m.update(prefix=7),
        '"files": "x" is not an object': lambda m: m.update(files="x"),
        '"runs[1].periods": "4" is not a whole number': lambda m: m["runs"][1].update(periods="4"),
        '"rules": 1 entries, expected n = 2': lambda m: m.update(rules=[5]),
        # an FMU's check also reads the set and the golden options
        '"params": missing (the exported parameter set': lambda m: m["files"].update(fmu="x.fmu"),
    }
    for k, (message, edit) in enumerate(edits.items()):
        folder = _fake_export(tmp_path / f"exp{k}")
        manifest = json.loads(open(os.path.join(folder, "export.json")).read())
        edit(manifest)
        open(os.path.join(folder, "export.json"), "w").write(json.dumps(manifest))
        rc, out, err = run_cli(["export", "--check", folder], capsys)
        assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1, err
        assert "export.json: " + message in err, err


def test_check_compares_the_golden_file_with_what_the_manifest_promises(tmp_path, capsys):
    """Fewer (or more) periods than export.json records fail the check (exit 1) before
    anything compiles; a row the test program would misread is bad input naming its line."""
    folder = _fake_export(tmp_path / "exp")
    path = os.path.join(folder, "golden.txt")
    whole = open(path).read().splitlines()
    first = next(i for i, line in enumerate(whole) if not line.startswith("#"))
    cut = whole[: first + 5]  # 5 of run 0's 6 periods, no run 1
    columns = len(golden.columns(2))
    edits = {
        "golden.txt holds 1 run: 5 periods (1 saturated); export.json promises 2 runs: 6 "
        "periods (1 saturated), 4 (1 saturated)": (1, cut),
        f"golden.txt:{first + 1}: {columns + 1} values, expected {columns}": (
            2,
            [*whole[:first], whole[first] + " 7", *whole[first + 1 :]],
        ),
        f"golden.txt:{first + 2}: 'x0.01' is not a number": (
            2,
            [*whole[: first + 1], whole[first + 1].replace(" ", " x", 1), *whole[first + 2 :]],
        ),
        f"golden.txt:{first}: the columns": (
            2,
            [*whole[: first - 1], whole[first - 1].replace("chi_hat", "chi"), *whole[first:]],
        ),
        f"golden.txt:{first + 7}: run index 3 after 0": (
            2,
            [*whole[: first + 6], "3" + whole[first + 6][1:], *whole[first + 7 :]],
        ),
    }
    for message, (status, lines) in edits.items():
        open(path, "w").write("\n".join(lines) + "\n")
        rc, out, err = run_cli(["export", "--check", folder], capsys)
        assert rc == status and out == "" and len(err.strip().splitlines()) == 1, err
        assert message in err, err


def test_check_holds_a_delayed_golden_file_to_the_delay_the_manifest_promises(tmp_path, capsys):
    """A delayed export's golden file keeps u_acting beside u (read back exactly); the check
    refuses one whose u_acting is not u delayed by the manifest's d (exit 1), and columns
    that are not the manifest's delay's (exit 2), before anything compiles."""
    from fxt_jax.export.check import check_golden

    folder = _fake_export(tmp_path / "exp", delay=2)
    path = os.path.join(folder, "golden.txt")
    manifest = json.loads(open(os.path.join(folder, "export.json")).read())
    table = check_golden(path, manifest)
    rows = table["run"] == 0
    np.testing.assert_array_equal(table["u_acting"][rows][2:], table["u"][rows][:-2])
    whole = open(path).read().splitlines()
    first = next(i for i, line in enumerate(whole) if not line.startswith("#"))
    late = whole[first + 3].split()
    late[6] = "0.5"  # run 0's u_acting at t_3: not u at t_1
    open(path, "w").write("\n".join([*whole[: first + 3], " ".join(late), *whole[first + 4 :]]))
    rc, out, err = run_cli(["export", "--check", folder], capsys)
    assert rc == 1 and out == "" and len(err.strip().splitlines()) == 1, err
    assert "golden.txt: run 0's u_acting is not u delayed by 2 periods" in err, err
    manifest["rig"]["delay"] = 0  # a manifest without the delay its golden file has
    open(os.path.join(folder, "export.json"), "w").write(json.dumps(manifest))
    rc, out, err = run_cli(["export", "--check", folder], capsys)
    assert rc == 2 and "the columns" in err and "u_acting" in err, err


def test_numpy_controller_sends_now_and_feeds_its_laws_the_command_of_d_calls_ago():
    """With delay d, step returns the command to send (clipped), u_acting is the one sent d
    calls earlier (0 before), and the laws are fed it: the paper law's last observer takes
    u = 0 in its first period under a delay, the command itself without one."""
    p = presets.get("tuned-case1")
    y0 = np.asarray(p.x0, float)
    ys = [y0 * (1 + 0.1 * j) for j in range(6)]
    ctl = Controller(p, TC, u_max=1.0, delay=2)
    ctl.reset(y0)
    sent, acting = [], []
    for y in ys:
        sent.append(ctl.step(y))
        acting.append(ctl.u_acting)
        assert abs(sent[-1]) <= 1.0
    assert acting == [0.0, 0.0, *sent[:-2]] and len(ctl.in_flight) == 2
    assert np.clip(ctl.in_flight, -1, 1).tolist() == sent[-2:]
    for d, u_first in ((1, 0.0), (0, None)):
        c = Controller(p, TC, u_max=1.0, delay=d)
        c.reset(y0)
        phi, psi = c.state.phi[-1], c.state.psi_hat[-1]
        u = c.step(y0)  # theta_hat = 0 and phi = y0: phi_n' = u_acting + Psi_hat_n
        assert c.state.phi[-1] == phi + TC * ((u if u_first is None else u_first) + psi)
    with pytest.raises(InputError, match="delay"):
        Controller(p, TC, delay=1.5)


def test_the_rig_quantizes_half_to_even_and_a_scenario_gives_one_world():
    """The encoder rounds half to even (as numpy's and jax's round, not C's round); a
    scenario's drawn lag is taken at its range's upper end, a drawn delay is refused (the
    controller is built for one)."""
    from fxt_jax.sim.scenario import BUILT_IN

    rig = Rig(quantization=(1.0, 0.0))
    got = rig.measured([[0.5, 0.3], [1.5, -0.7], [-2.5, 2.5]])
    np.testing.assert_array_equal(got, [[0.0, 0.3], [2.0, -0.7], [-2.0, 2.5]])
    assert rig_of(BUILT_IN["robust-arm-rig"], 2) == Rig(1, (2 * np.pi / 4096, 0.0), 0.01)
    assert rig_of({"quantization": 0.5}, 2) == Rig(0, (0.5, 0.5), None)
    with pytest.raises(InputError, match="one delay"):
        rig_of({"delay": {"uniform": [0, 2]}}, 2)


def test_a_delayed_export_says_which_u_acts_when():
    """The header bakes the delay in and keeps a queue only with one; the README's timing
    diagram shows the returned command acting d ticks later and says to send it at once;
    quantization and the lag are said to be the plant's."""
    from fxt_jax.export.readme_baselines import rig_section

    for name in ("tuned-case1", "pid"):
        p = presets.get(name)
        assert "#define FXT_DELAY 0 " in c_code.header(p, TC, u_max=20.0)
        text = c_code.header(p, TC, u_max=20.0, delay=2, prefix="arm")
        assert "#define ARM_DELAY 2 " in text and "queue[ARM_DELAY]" in text
        assert "return arm__clip(c->u_command);" in text or "return arm__clip(sigma);" in text
    rig = {"delay": 1, "quantization": [0.001, 0.0], "actuator_lag": 0.005}
    text = rig_section({"prefix": "arm", "rig": rig})
    acting = next(line for line in text.splitlines() if line.startswith("acting"))
    assert acting.split()[2:5] == ["0", "u0", "u1"], acting
    assert "**send now**" in text and "send the return value at once" in text
    assert "the plant's world" in text and "tau = 0.005 s" in text
    assert rig_section({"prefix": "arm", "rig": Rig().as_dict()}) == ""


def test_a_delayed_fmu_shows_the_acting_control_without_direct_feedthrough():
    """With a delay the FMU has the output u_acting (no input feeds it: it was sent d periods
    ago), after saturated, and the parameters move up by one value reference."""
    from xml.etree import ElementTree

    from fxt_jax.export import fmu

    p = presets.get("pid")
    plain = fmu.variables(p, TC, 20.0, True)
    variables = fmu.variables(p, TC, 20.0, True, delay=1)
    by_name = {v.name: v for v in variables}
    assert "u_acting" not in {v.name for v in plain}
    assert by_name["u_acting"].vr == p.n + 4 and by_name["u_acting"].causality == "output"
    assert by_name["Tc"].vr == p.n + 5 == {v.name: v for v in plain}["Tc"].vr + 1
    assert "the command to send at t" in by_name["u"].description
    xml = fmu.model_description(
        variables,
        model_identifier="fxt",
        guid="{0}",
        description="",
        version="",
        sources=["fxt_fmu.c"],
        control_period=TC,
        stop_time=1.0,
    )
    index = {v.name: k + 1 for k, v in enumerate(variables)}
    outputs = ElementTree.fromstring(xml).find("ModelStructure/Outputs")
    deps = {int(u.get("index")): u.get("dependencies") for u in outputs}
    assert deps[index["u_acting"]] == "" and deps[index["u"]] == "1 2"


def test_check_without_a_compiler_exits_2_with_a_clear_message(tmp_path, capsys, monkeypatch):
    folder = _fake_export(tmp_path / "exp")
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    rc, out, err = run_cli(["export", "--check", folder], capsys)
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert "no C compiler found" in err


@pytest.mark.parametrize(
    "argv,message",
    [
        (["--preset", "tuned-case1"], "--control-period TC is required"),
        (["--preset", "tuned-case1", "--control-period", "0.0105"], "--control-period 0.0105"),
        (["--preset", "tuned-case1", "--control-period", "-1"], "--control-period"),
        (["--preset", "tuned-case1", "--control-period", "0.01", "--u-max", "0"], "--u-max"),
        (["--preset", "tuned-case1", "--control-period", "0.01", "--prefix", "9x"], "--prefix"),
        (["--preset", "tuned-case1", "--control-period", "0.01", "--no-anti-windup"], "--u-max"),
        (["--preset", "tuned-case1", "--control-period", "0.01", "--t1", "5.005"], "--t1"),
        (["--control-period", "0.01"], "--preset NAME or --params FILE"),
        # a limit, a period or a gain the export's real type cannot hold (0 or inf in float)
        (
            ["--preset", "tuned-case1", "--control-period", "0.01", "--u-max", "1e-300"],
            "--u-max 1e-300: must be in [1.175e-38, 3.403e+38] for --real float",
        ),
        (
            ["--preset", "tuned-case1", "--control-period", "0.01", "--u-max", "1e300"],
            "--u-max 1e300: must be in [1.175e-38, 3.403e+38] for --real float",
        ),
        (
            ["--preset", "tuned-case1", "--control-period", "0.01", "--set", "psi=1e-50"],
            "--set psi=1e-50: psi = 1e-50 is beyond --real float: float holds 0 and 1.175e-38",
        ),
        (
            ["--preset", "pid", "--control-period", "0.01", "--set", "gains.kp=1e39"],
            "--set gains.kp=1e39: gains.kp = 1e+39 is beyond --real float",
        ),
        (["--preset", "nope", "--control-period", "0.01"], "--preset"),
        (
            ["--preset", "pid", "--control-period", "0.01", "--delay", "1.5"],
            "--delay 1.5: must be a whole number of control periods",
        ),
        (
            ["--preset", "pid", "--scenario", "robust-arm-rig", "--delay", "1000"],
            "--delay 1000: must be shorter than the horizon",
        ),
    ],
)
def test_export_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, argv, message):
    out = tmp_path / "exp"
    argv = [*argv, "--real", "float"] if "float" in message else argv
    rc, stdout, err = run_cli(["export", *argv, "--out", str(out)], capsys)
    assert rc == 2 and stdout == "" and len(err.strip().splitlines()) == 1, err
    assert message in err and err.startswith("fxt export: error:"), err
    assert not out.exists()


def test_export_refuses_a_full_folder_and_check_refuses_what_is_not_an_export(tmp_path, capsys):
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("mine")
    argv = ["export", "--preset", "tuned-case1", "--control-period", "0.01", "--out", str(full)]
    rc, _, err = run_cli(argv, capsys)
    assert rc == 2 and "--force" in err and (full / "keep.txt").read_text() == "mine"
    for argv, message in (
        (["--check", str(full)], "not an fxt export folder"),
        (["--check", str(tmp_path / "none")], "no such folder"),
        (["--check", str(full / "keep.txt")], "a file, not a folder: give the folder fxt export"),
        (["--check", str(full), "--preset", "tuned-case1"], "takes no --preset"),
        (["--check", str(full), "--steps", "0"], "--steps"),
        # more timed steps than the timing program can hold is bad input naming --steps
        (["--check", str(full), "--steps", str(10**12)], "--steps 1000000000000: must be in [1,"),
        (["--check", str(full), "--prefix", ""], "takes no --prefix"),
        (["--check", str(full), "--delay", "1"], "takes no --delay"),
    ):
        rc, _, err = run_cli(["export", *argv], capsys)
        assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err


def test_fmu_model_description_and_a_source_only_fmu_without_the_fmi_headers(tmp_path, monkeypatch):
    """Without FMPy's FMI headers the FMU is source-only and says so; its modelDescription.xml
    reads against FMI 2.0's schema, lists its sources, makes u depend on every y, shows Tc,
    the limit and the gains as fixed parameters (n = 3 and a baseline); the GUID is a
    function of the contents; and a check without FMPy says what it did not check."""
    import zipfile

    from fmpy import read_model_description

    from fxt_jax.export import fmu, fmu_check

    monkeypatch.setattr(fmu, "fmi2_headers", lambda: None)
    for name, gain in (("chain3", "kappa[3]"), ("pid", "gains.kp")):
        p = presets.get(name)
        header = c_code.header(p, TC, u_max=20.0, prefix="ctl")
        path = tmp_path / f"{name}.fmu"
        args = dict(header=header, params=p, control_period=TC, u_max=20.0, prefix="ctl")
        built = fmu.write_fmu(path, **args)
        assert built.platform is None and "source-only" in built.note and "FMPy" in built.note
        assert fmu.write_fmu(tmp_path / "again.fmu", **args).guid == built.guid
        assert zipfile.ZipFile(path).namelist() == [
            "modelDescription.xml",
            "sources/ctl_fmu.c",
            "sources/ctl_controller.h",
        ]
        md = read_model_description(str(path))  # against FMI 2.0's schema (the validator's
        # other checks, a second each, run on every kind's FMU in the slow tier)
        assert md.guid == built.guid and md.coSimulation.modelIdentifier == "ctl"
        (build,) = md.buildConfigurations  # <SourceFiles> as FMPy reads it
        assert build.modelIdentifier == "ctl"
        assert build.sourceFileSets[0].sourceFiles == ["ctl_fmu.c"]
        var = {v.name: v for v in md.modelVariables}
        inputs = [var[f"y[{i + 1}]"] for i in range(p.n)]
        assert [float(v.start) for v in inputs] == list(np.asarray(p.x0, float))
        for out in md.outputs:
            assert out.variable.name in ("u", "u_command", "saturated")
            assert out.dependencies == inputs
        assert float(var["Tc"].start) == TC and var["Tc"].unit == "s"
        assert float(var["u_max"].start) == 20.0 and var[gain].variability == "fixed"
        assert var[gain].causality == "parameter"
        assert var["u"].unit == ("N.m" if p.plant == "one-link-arm" else None)
    monkeypatch.setattr(fmu_check, "have_fmpy", lambda: False)
    manifest = {"files": {"fmu": "pid.fmu"}, "real": "double", "control_period": TC}
    skipped = fmu_check.check_fmu(tmp_path, manifest, {})
    assert skipped.passed and skipped.replay is None and "FMPy is not installed" in skipped.skipped


def test_a_damaged_fmu_is_a_failed_check_naming_what_is_wrong(tmp_path, monkeypatch):
    """An FMU that is empty, cut short, not a zip or damaged inside, or whose
    modelDescription.xml lacks a variable the check drives, fails the check with a reason
    (CheckFailed, one line from the CLI) rather than zipfile's or FMPy's exception."""
    import io
    import zipfile

    from fxt_jax.export import fmu, fmu_check, fmu_xml
    from fxt_jax.export.cc import CheckFailed

    monkeypatch.setattr(fmu, "fmi2_headers", lambda: None)  # source-only: nothing compiled
    p = presets.get("tuned-case1")
    path = tmp_path / "ctl.fmu"
    header = c_code.header(p, TC, u_max=20.0, prefix="ctl")
    fmu.write_fmu(path, header=header, params=p, control_period=TC, u_max=20.0, prefix="ctl")
    whole = path.read_bytes()
    flipped = bytearray(whole)
    flipped[len(whole) // 3] ^= 0xFF
    manifest = {"files": {"fmu": "ctl.fmu"}, "real": "double", "control_period": TC}
    damaged = {b"": "not a readable zip", whole[: len(whole) // 2]: "not a readable zip"}
    damaged |= {b"hello": "not a readable zip", bytes(flipped): "zip archive"}
    for data, words in damaged.items():
        path.write_bytes(data)
        with pytest.raises(CheckFailed, match=words):
            fmu_check.check_fmu(tmp_path, manifest, {})
    md = zipfile.ZipFile(io.BytesIO(whole)).read("modelDescription.xml").decode()
    with zipfile.ZipFile(path, "w") as zf:  # a binary folder, so the variables are read
        zf.writestr("modelDescription.xml", md.replace('name="u"', 'name="u_out"'))
        zf.writestr("binaries/linux64/ctl.so", b"")
    with pytest.raises(ValueError, match="no variable 'u'"):
        fmu_check.FMUController(path)
    # two variables on one value reference (FMPy's validator passes it): a problem of the check
    (tmp_path / "whole.fmu").write_bytes(whole)
    assert fmu_xml.reference_clashes(tmp_path / "whole.fmu") == []
    vr_u = re.search(r'name="u" valueReference="(\d+)"', md).group(1)
    twin = re.sub(r'(name="u_command" valueReference=")\d+', rf"\g<1>{vr_u}", md)
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("modelDescription.xml", twin)
    assert fmu_xml.reference_clashes(path) == [
        f"variable 'u_command' has the valueReference {vr_u} of 'u' (Real): the wrapper "
        "declares no aliases"
    ]
    with pytest.raises(CheckFailed, match="is not the export's: variable 'u_command' has"):
        fmu_check.check_fmu(tmp_path, manifest, {})


# --- slow: compiling C ----------------------------------------------------------------------


def compilers():
    found = [shutil.which(c) for c in ("gcc", "clang")]
    return [c for c in found if c] or [shutil.which("cc")]


def test_cli_export_and_check_tuned_case1_double_and_float(tmp_path, capsys):
    from fxt_jax.export.check import compile_c, find_compiler

    out = str(tmp_path / "tuned-case1")
    argv = ["export", "--preset", "tuned-case1", "--control-period", "0.01", "--u-max", "20"]
    rc, stdout, err = run_cli([*argv, "--fmu", "--out", out], capsys)
    assert rc == 0, err
    assert "FMU fxt.fmu (FMI 2.0 Co-Simulation): binary for linux64 built with" in stdout
    files = sorted(os.listdir(out))
    assert files == sorted(
        [
            "README.md",
            "export.json",
            "fxt.fmu",
            "fxt_controller.h",
            "golden.txt",
            "test_fxt_controller.c",
            "time_fxt_controller.c",
        ]
    )
    manifest = json.loads(open(os.path.join(out, "export.json")).read())
    assert any(r["saturated_periods"] > 0 for r in manifest["runs"]), "no saturation episode"
    for real, tolerance in (("double", 1e-9), ("float", 1e-4)):
        rc, stdout, err = run_cli(["export", "--check", out, "--real", real], capsys)
        assert rc == 0, err
        found = re.search(r"max relative difference (\S+) \(u\), (\S+) \(state\)", stdout)
        assert found and max(float(found[1]), float(found[2])) <= tolerance, stdout
        assert re.search(r"ns per step min \d+ / median \d+ / max \d+ over 100000", stdout)
        assert "fraction of the period" in stdout and "no warnings" in stdout
        # the FMU (double, as exported) through FMPy: validated, replayed, closed with the plant
        assert "FMU fxt.fmu: FMPy's validator: no problems" in stdout, stdout
        replayed = re.search(
            r"FMU golden replay .*: 2002 periods .* \(u\), (\S+) \(state\)", stdout
        )
        assert replayed and "tolerance 1e-09: pass" in stdout, stdout
        assert "FMU closed with the plant: settled, settling time 1.818 s (JAX: settled, " in stdout
        assert stdout.count(": pass") == 3, stdout
    # the test program itself refuses a row with a value beyond its columns (exit 2)
    exe = tmp_path / "test_by_hand"
    compile_c(find_compiler(), [os.path.join(out, "test_fxt_controller.c")], exe, out)
    extra = tmp_path / "extra.txt"
    text = open(os.path.join(out, "golden.txt")).read().splitlines()
    extra.write_text("\n".join(line if line.startswith("#") else line + " 1" for line in text))
    done = subprocess.run([str(exe), str(extra)], capture_output=True, text=True)
    assert done.returncode == 2 and "malformed row" in done.stderr, done
    # a golden control off by 1e-6 of the peak fails the test: exit 1, one line
    path = os.path.join(out, "golden.txt")
    lines = open(path).read().splitlines()
    row = next(i for i, line in enumerate(lines) if line.startswith("1 ") and " 20 1 " in line)
    cells = lines[row].split()
    cells[4] = repr(float(cells[4]) * (1 + 1e-6))  # u of order n = 2: run t y1 y2 u
    lines[row] = " ".join(cells)
    open(path, "w").write("\n".join(lines) + "\n")
    rc, stdout, err = run_cli(["export", "--check", out], capsys)
    assert rc == 1 and "golden test failed" in err and len(err.strip().splitlines()) == 1, err
    # a header that does not compile: exit 1 naming the compiler's first complaint
    header = os.path.join(out, "fxt_controller.h")
    open(header, "a").write("static void unused_function(void) {}\n")  # -Wunused-function
    rc, stdout, err = run_cli(["export", "--check", out], capsys)
    assert rc == 1 and "refused test_fxt_controller.c" in err, err


KINDS = {
    "tuned-case1": ("tuned-case1", {}, [2.0, -2.0], 5.0, True),
    "tuned-robust-arm": ("tuned-robust-arm", {}, None, 20.0, True),
    "finite-time": ("tuned-case1", {"controller": "finite-time"}, [2.0, -2.0], 5.0, True),
    "chain3": ("chain3", {}, None, 20.0, True),
    "grid-rules": ("paper-case1-damped", {"rules": "grid"}, [1.0, -1.0], 8.0, True),
    "no-anti-windup": ("tuned-case1", {}, [2.0, -2.0], 5.0, False),
    "no-limit": ("tuned-case1", {}, None, None, True),
}


#: the kinds whose export also writes and checks the FMU (every law, n = 2 and 3, no limit;
#: sta's FMU is written source-only and built from its sources by the check)
FMU_KINDS = {"tuned-case1", "finite-time", "chain3", "no-limit", "pid", "adrc-chain3", "sta"}


def assert_fmu_checked(result, tolerance: float, built_for_check: bool = False) -> None:
    """The FMU of an export passed FMPy's validator, its golden replay (controls, states,
    flags within ``tolerance``) and its closed loop (the JAX run's status, settling time
    within one period, controls and states within ``tolerance``)."""
    fmu = result.fmu
    assert fmu is not None and fmu.skipped is None and fmu.problems == [], fmu
    assert fmu.built_for_check == built_for_check
    r, lp = fmu.replay, fmu.loop
    assert r.periods == result.test.periods and r.flags_differ == 0, r
    assert max(r.max_rel_u, r.max_rel_state) <= tolerance, r
    assert lp.status == lp.jax_status and abs(lp.settling_time - lp.jax_settling_time) <= TC
    assert max(lp.max_rel_u, lp.max_rel_x) <= tolerance and fmu.passed, lp


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_c_controller_closed_with_the_plant_reproduces_the_jax_run(kind, tmp_path):
    from fxt_jax.export.check import CController, check_export

    name, changes, x0, u_max, anti_windup = KINDS[kind]
    p = presets.get(name).replace(**changes)
    if x0 is not None:
        p = p.replace(x0=np.asarray(x0))
    done = write_export(
        tmp_path / kind,
        p,
        TC,
        u_max=u_max,
        anti_windup=anti_windup,
        options=SHORT,
        fmu=kind in FMU_KINDS,
    )
    first = done.runs[0]
    if u_max is not None:
        assert any(r.saturated.any() for r in done.runs), "the golden runs never saturate"
    traj, _ = golden.sampled_run(p, TC, u_max, anti_windup, options=SHORT)
    numpy_u, _, _ = replay(Controller(p, TC, u_max, anti_windup), first.y)
    assert max_norm_rel(numpy_u, first.u) < 1e-12
    for real, tolerance in (("double", 1e-9), ("float", 1e-4)):
        result = check_export(tmp_path / kind, real, timing=False, fmu=real == "double")
        assert result.test.passed and result.test.max_rel_u <= tolerance, result.test.line
        if kind in FMU_KINDS and real == "double":
            assert_fmu_checked(result, tolerance)
        loop = close_loop(CController(tmp_path / kind, real), p, TC, SHORT)
        assert loop.status == first.summary["status"], (real, loop.status)
        assert abs(loop.settling_time - first.summary["settling_time"]) <= TC
        assert max_norm_rel(loop.u, np.asarray(traj.u)) <= tolerance, real


@pytest.mark.parametrize("compiler", compilers(), ids=os.path.basename)
def test_header_compiles_warning_free_and_two_prefixes_share_a_program(compiler, tmp_path):
    from fxt_jax.export.check import CFLAGS

    strict = ("-Wshadow", "-Wconversion", "-Wdouble-promotion", "-Wfloat-equal", "-Wundef")
    p_arm = presets.get("tuned-case1")
    p_chain = presets.get("chain3").replace(controller="finite-time")
    (tmp_path / "fxt_controller.h").write_text(c_code.header(p_arm, TC, u_max=20.0))
    (tmp_path / "chain_controller.h").write_text(  # with a delay's queue (the first u is
        c_code.header(p_chain, 0.005, real="float", prefix="chain", delay=2)  # the same)
    )
    (tmp_path / "main.c").write_text(
        """#include <stdio.h>
#include "fxt_controller.h"
#include "chain_controller.h"
int main(void) {
    fxt_controller a; chain_controller b;
    FXT_REAL ya[FXT_N] = {0.5, -1.5}; CHAIN_REAL yb[CHAIN_N] = {0.1f, 0.0f, 0.0f};
    fxt_init(&a, ya); chain_init(&b, yb);
    printf("%.17g %.9g\\n", (double)fxt_step(&a, ya), (double)chain_step(&b, yb));
    return 0;
}
"""
    )
    for use_float in (0, 1):
        cmd = [compiler, *CFLAGS, *strict, f"-DFXT_USE_FLOAT={use_float}", "-I", str(tmp_path)]
        exe = tmp_path / f"main{use_float}"
        done = subprocess.run(
            [*cmd, str(tmp_path / "main.c"), "-o", str(exe), "-lm"], capture_output=True, text=True
        )
        assert done.returncode == 0 and done.stderr == "", done.stderr
        values = [float(v) for v in subprocess.check_output([str(exe)], text=True).split()]
        first_u = Controller(p_arm, TC, 20.0)
        first_u.reset([0.5, -1.5])
        chain = Controller(p_chain, 0.005, dtype=np.float32)
        chain.reset([0.1, 0.0, 0.0])
        assert values[0] == pytest.approx(
            first_u.step([0.5, -1.5]), rel=1e-12 if not use_float else 1e-5
        )
        assert values[1] == pytest.approx(chain.step([0.1, 0.0, 0.0]), rel=1e-5)


def test_fmu_keeps_the_fmi_contract(tmp_path):
    """Through FMPy's FMU2Slave: u for the y set now (in initialisation too) without
    advancing the state, one Tc per doStep, refusals with fmi2Error and a log line (another
    step, a point off the grid, a baked-in parameter changed, an output set, unsupported
    functions, another GUID), two instances apart, and the numpy Controller's controls and
    state throughout."""
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    from fxt_jax.export import fmu
    from fxt_jax.export.fmu_check import FMUController

    p = presets.get("tuned-case1").replace(x0=np.array([2.0, -2.0]))
    path = tmp_path / "arm.fmu"
    header = c_code.header(p, TC, u_max=5.0, prefix="arm")
    built = fmu.write_fmu(path, header=header, params=p, control_period=TC, u_max=5.0, prefix="arm")
    assert built.platform == "linux64", built.note
    ys = [np.array([2.0, -2.0]) * (1 - 0.01 * j) for j in range(30)]
    numpy_ctl = Controller(p, TC, u_max=5.0)
    numpy_ctl.reset(ys[0])
    want = [numpy_ctl.step(y) for y in ys]
    with FMUController(path) as a, FMUController(path, "other") as b:
        s, var = a._slave, {v.name: v.valueReference for v in a.model.modelVariables}

        def refused(call, *words):
            with pytest.raises(FMICallException, match="status 3"):
                call()
            assert all(w in a.log[-1] for w in words), a.log[-1]

        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.setReal(a._y, list(ys[1]))
        s.setReal(a._y, list(ys[0]))  # the y of initialisation is the last one set
        s.setReal([var["Tc"]], [TC])  # the baked-in value: accepted
        refused(lambda: s.setReal([var["Tc"]], [0.02]), "Tc = 0.01 is baked into", "0.02")
        assert s.getReal(a._u)[0] == pytest.approx(want[0], rel=1e-12)
        assert s.getBoolean(a._sat)[0]  # |u_command| > 5 from x0 = (2, -2)
        s.exitInitializationMode()
        a._k, a._started = 0, True
        assert a.state[4] == float(p.chi_hat0)  # state.chi_hat, before the first step
        refused(lambda: s.doStep(0.0, 2 * TC), "step of 0.02 s is refused", "Tc = 0.01 s")
        refused(lambda: s.doStep(0.0, TC / 2), "step of 0.005 s")
        refused(lambda: s.doStep(0.05, TC), "0.05 s is not the next control instant")
        refused(lambda: s.doStep(0.0, float("nan")), "step of nan s is refused")  # NaN too
        refused(lambda: s.doStep(float("nan"), TC), "point nan s is not the next")
        refused(lambda: s.setReal([var["u"]], [1.0]), "not an input or a parameter")
        refused(lambda: s.getFMUstate(), "fmi2GetFMUstate", "not supported")
        refused(lambda: s.getDirectionalDerivative([var["u"]], [1], [1.0]), "not supported")
        b.reset(ys[5])  # another instance, elsewhere
        got = [a.step(y) for y in ys]
        states = a.state
        np.testing.assert_allclose(got, want, rtol=1e-12)
        assert a.u_command == pytest.approx(numpy_ctl.u_command, rel=1e-12)
        np.testing.assert_allclose(states[:2], numpy_ctl.state.psi_hat, rtol=1e-12, atol=1e-15)
        assert states[4] == pytest.approx(numpy_ctl.state.chi_hat, rel=1e-12)
        fresh = Controller(p, TC, u_max=5.0)
        fresh.reset(ys[5])
        assert b.step(ys[5]) == pytest.approx(fresh.step(ys[5]), rel=1e-12)  # b stood apart
        other = FMU2Slave(guid="{0}", unzipDirectory=a._dir, modelIdentifier="arm")
        with pytest.raises(Exception, match="Failed to instantiate"):
            other.instantiate(callbacks=a._callbacks)
        assert "GUID {0} is not this FMU's" in a.log[-1], a.log[-1]


def test_driving_the_header_with_fxt_simulate_states_reproduces_its_controls(tmp_path, capsys):
    from fxt_jax.export.check import CController

    common = ["--preset", "tuned-case1", "--set", "x0=2,-2", "--control-period", "0.01"]
    rc, _, err = run_cli(
        ["simulate", *common, "--u-max", "5", "--t1", "5", "--out", str(tmp_path / "sim")], capsys
    )
    assert rc == 0, err
    rc, _, err = run_cli(
        ["export", *common, "--u-max", "5", "--t1", "5", "--out", str(tmp_path / "exp")], capsys
    )
    assert rc == 0, err
    data = np.load(tmp_path / "sim" / "trajectory.npz")
    y, u = data["x"][::M], data["u"][::M]  # at the period starts: the sample and its control
    assert np.any(np.abs(u) == 5.0)
    for real, tolerance in (("double", 1e-9), ("float", 1e-4)):
        got, _, _ = replay(CController(tmp_path / "exp", real), y)
        assert max_norm_rel(got, u) <= tolerance, real


def test_a_set_that_diverges_at_the_period_is_refused_and_nothing_written(tmp_path, capsys):
    out = tmp_path / "exp"
    argv = ["export", "--preset", "chain3", "--set", "x0=0.6,0,0", "--control-period", "0.01"]
    rc, stdout, err = run_cli([*argv, "--u-max", "20", "--out", str(out)], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "diverges at" in err, err
    assert not out.exists()


def _made_up_run(params, label, control_period, u_max, anti_windup, options, rig=None):
    """A golden run without JAX (no rig): from x0 = s x0_set, the peak |u| is 150 s and the
    loop diverges beyond s = 19.4 (as tuned-case1's does near there)."""
    scale = float(params.x0[0]) / 0.5
    t = np.arange(11) * control_period
    u = np.clip(150.0 * scale * np.exp(-t), -u_max, u_max)
    diverged = scale > 19.4
    state = {name: np.zeros((11, 2)) for name in ("psi_hat", "phi", "theta_norm")}
    summary = {"status": "diverged" if diverged else "settled", "settling_time": 0.1}
    return golden.GoldenRun(
        label=label,
        x0=np.asarray(params.x0, np.float64),
        t=t,
        y=np.zeros((11, 2)),
        u=u,
        saturated=np.abs(u) >= u_max,
        state={**state, "chi_hat": np.zeros(11)},
        summary={**summary, "peak_u": float(np.max(np.abs(u))), "diverged_at": 0.05},
    )


def test_a_limit_no_golden_run_reaches_is_reported_not_hidden(tmp_path, capsys, monkeypatch):
    """A limit that only a diverging loop reaches: the scaled starts climb to x0 * 24 (which
    diverges) and the bisection closes in on 19.4; the export says so on stderr, in
    export.json and in its README. A reachable limit is found on the way (exercised)."""
    monkeypatch.setattr(golden, "_run", _made_up_run)
    argv = ["export", "--preset", "tuned-case1", "--control-period", "0.01", "--t1", "0.1"]
    rc, stdout, err = run_cli([*argv, "--u-max", "1e6", "--out", str(tmp_path / "a")], capsys)
    note = (
        "no golden run reaches the limit |u| = 1e+06: the largest start tried below it, x0 * "
        "19.375, peaks at |u| = 2906, and x0 * 19.5 diverges"
    )
    assert rc == 0 and f"fxt export: warning: {note}" in err, err
    manifest = json.loads((tmp_path / "a" / "export.json").read_text())
    assert manifest["saturation"]["exercised"] is False and len(manifest["runs"]) == 1
    assert note in manifest["saturation"]["note"]
    assert f"**Not checked: saturation.** N{note[1:]}" in (tmp_path / "a" / "README.md").read_text()
    rc, stdout, err = run_cli([*argv, "--u-max", "2000", "--out", str(tmp_path / "b")], capsys)
    manifest = json.loads((tmp_path / "b" / "export.json").read_text())
    assert rc == 0 and err == "" and manifest["saturation"]["exercised"] is True, err
    assert manifest["runs"][1]["label"] == "x0 * 16"


# --- the baselines: pid, adrc, sta ----------------------------------------------------------

BASELINE_STATE = {"pid": "z", "adrc": "zhat", "sta": "v"}


def baseline_set(preset, controller=None, x0=None, **gains):
    """A baseline set: ``preset`` (converted to ``controller`` with its default gains), some
    gains changed."""
    from fxt_jax.params.baseline_sets import converted
    from fxt_jax.params.schema import from_dict

    raw = presets.as_dict(preset)
    if controller:
        raw = converted(raw, controller, 1.0)  # the plants used here have input gain 1
    raw["gains"] = {**raw["gains"], **gains}
    if x0 is not None:
        raw["x0"] = list(x0)
    return from_dict(raw)


@pytest.fixture(scope="module")
def baseline_runs():
    """Each baseline preset from its x0 with |u| <= 5 over 2 s, run when first asked for: all
    three saturate in the first periods."""

    class Runs(dict):
        def __missing__(self, name):
            p = presets.get(name)
            self[name] = (p, golden.golden_runs(p, TC, 5.0, options=SimOptions(t1=2.0)))
            return self[name]

        def items(self):
            return [(name, self[name]) for name in ("pid", "adrc", "sta")]

    return Runs()


def _have_cc() -> bool:
    from fxt_jax.export.check import NoCompiler, find_compiler

    try:
        return bool(find_compiler())
    except NoCompiler:
        return False


needs_cc = pytest.mark.skipif(not _have_cc(), reason="no C compiler (cc, gcc, clang, $CC)")


@pytest.mark.parametrize("name", ["pid", "adrc", "sta"])
def test_baseline_numpy_controller_replays_the_jax_sampled_loop(name, baseline_runs):
    p, (run,) = baseline_runs[name]
    assert m_saturated(run) and run.summary["status"] == "settled"
    controller = Controller(p, TC, u_max=5.0)
    us, states, flags = replay(controller, run.y)
    assert max_norm_rel(us, run.u) < 1e-9
    np.testing.assert_allclose(us, run.u, rtol=1e-9, atol=1e-9 * np.max(np.abs(run.u)))
    np.testing.assert_array_equal(flags, run.saturated)
    key = BASELINE_STATE[name]
    got = np.asarray([np.asarray(getattr(s, key)) for s in states])
    assert max_norm_rel(got, run.state[key]) < 1e-9
    f32, _, _ = replay(Controller(p, TC, u_max=5.0, dtype=np.float32), run.y)
    assert max_norm_rel(f32, run.u) < 1e-4


def test_baseline_golden_file_holds_the_controllers_own_state(baseline_runs, tmp_path):
    for name, (p, runs) in baseline_runs.items():
        path = tmp_path / f"{name}.txt"
        path.write_text(golden.to_text(runs))
        back = golden.read_text(path)
        key = BASELINE_STATE[name]
        assert set(back) == {"run", "t", "y", "u", "saturated", key}
        np.testing.assert_array_equal(back[key], runs[0].state[key])
        assert golden.columns(p.n, name)[4 + p.n :] == golden.state_columns(runs[0].state)


def test_super_twisting_sign_and_root_of_zero_are_zero():
    """sign(0) = 0 and |s|^(1/2) sign(s) = 0 at s = 0: on the surface u is v and v stays."""
    p = presets.get("sta")
    c1 = float(p.gains["c1"])
    for dtype in (np.float64, np.float32):
        ctl = Controller(p, TC, dtype=dtype)
        ctl.reset([0.0, 0.0])
        assert ctl.step([0.0, 0.0]) == 0.0 and ctl.state.v == 0.0
        ctl.step([0.1, 0.0])  # s = c1 / 10 > 0: v = -Tc k2
        v = float(ctl.state.v)
        assert v == pytest.approx(-TC * float(p.gains["k2"]), rel=1e-6)
        assert ctl.step([1.0, -c1]) == v and float(ctl.state.v) == v  # s = 0 exactly


@pytest.mark.parametrize("name", ["pid", "adrc", "sta"])
def test_baseline_header_is_plain_c99_with_its_constants_and_the_prefix_renames(name):
    from fxt_jax.export.baselines import baseline_gains

    p = presets.get(name)
    text = c_code.header(p, TC, u_max=5.0, prefix="arm", source="/tmp/fxt_set.json")
    assert re.findall(r"#include\s*\S+", text) == ["#include <math.h>"]
    for word in ("malloc", "free(", "printf", "FILE", "extern"):
        assert word not in text, word
    assert all(line.startswith("    ") for line in text.splitlines() if "static const" in line)
    code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    assert not re.search(r"\bfxt_|\bFXT_", code), "a symbol kept the default prefix"
    assert "arm_step(" in code and "ARM_N 2" in code and f'ARM_CONTROLLER "{name}"' in code
    assert "ARM_ANTI_WINDUP 1" in code and "ARM_U_MAX ARM__K(5.0)" in code
    assert f"Controller `{name}`" in text and "/tmp/fxt_set.json" in text
    g = baseline_gains(p, TC)
    baked = [*g.k] + ([*g.ad.ravel(), *g.bd.ravel()] if name == "adrc" else [])
    for value in baked:  # every constant as its shortest round-trip float64 literal
        assert f"ARM__K({c_code.literal(value)})" in code, value


# --- slow: the baselines' C headers -----------------------------------------------------------

BASELINE_KINDS = {
    "pid": ("pid", None, {}, None, 5.0, True),
    "pid-back-calculation": ("pid", None, {"kb": 2.0}, None, 5.0, True),
    "pid-no-anti-windup": ("pid", None, {}, None, 5.0, False),
    "adrc": ("adrc", None, {}, None, 5.0, True),
    "adrc-no-anti-windup": ("adrc", None, {}, None, 5.0, False),
    "adrc-chain3": ("chain3", "adrc", {}, None, 20.0, True),
    "sta": ("sta", None, {}, None, 5.0, True),
    "sta-no-limit": ("sta", None, {}, None, None, True),
    "sta-chain3": ("chain3", "sta", {}, None, 20.0, True),
}


@needs_cc
@pytest.mark.parametrize("kind", sorted(BASELINE_KINDS))
def test_baseline_c_header_reproduces_the_jax_run(kind, tmp_path, monkeypatch):
    from fxt_jax.export import fmu
    from fxt_jax.export.check import CController, check_export

    preset, controller, gains, x0, u_max, anti_windup = BASELINE_KINDS[kind]
    p = baseline_set(preset, controller, x0, **gains)
    with monkeypatch.context() as patch:
        if kind == "sta":  # no FMI headers at export time: a source-only FMU
            patch.setattr(fmu, "fmi2_headers", lambda: None)
        done = write_export(
            tmp_path / kind,
            p,
            TC,
            u_max=u_max,
            anti_windup=anti_windup,
            options=SHORT,
            fmu=kind in FMU_KINDS,
        )
    if kind == "sta":
        assert done.fmu.platform is None and "FMPy" in done.fmu.note, done.fmu
    first = done.runs[0]
    if u_max is not None:
        assert any(r.saturated.any() for r in done.runs), "the golden runs never saturate"
    readme = (tmp_path / kind / "README.md").read_text()
    assert f"baseline controller `{p.controller}`" in readme and "## Equations" in readme
    assert all(f"{key} = {float(v):g}" in readme for key, v in p.gains.items())
    traj, _ = golden.sampled_run(p, TC, u_max, anti_windup, options=SHORT)
    numpy_u, _, _ = replay(Controller(p, TC, u_max, anti_windup), first.y)
    assert max_norm_rel(numpy_u, first.u) < 1e-9
    for real, tolerance in (("double", 1e-9), ("float", 1e-4)):
        result = check_export(tmp_path / kind, real, timing=False, fmu=real == "double")
        assert result.test.passed and result.test.max_rel_u <= tolerance, result.test.line
        assert result.test.flags_differ == 0 or real == "float", result.test.line
        if kind in FMU_KINDS and real == "double":
            assert_fmu_checked(result, tolerance, built_for_check=kind == "sta")
        c = CController(tmp_path / kind, real)
        loop = close_loop(c, p, TC, SHORT)
        assert loop.status == first.summary["status"], (real, loop.status)
        assert abs(loop.settling_time - first.summary["settling_time"]) <= TC
        assert max_norm_rel(loop.u, np.asarray(traj.u)) <= tolerance, real
        key = BASELINE_STATE[p.controller]
        assert np.asarray(getattr(c.state, key)).shape == np.shape(first.state[key][0])


@needs_cc
def test_baseline_headers_compile_warning_free_beside_the_paper_law_any_prefixes(tmp_path):
    from fxt_jax.export.check import CFLAGS, CController

    strict = ("-Wshadow", "-Wconversion", "-Wdouble-promotion", "-Wfloat-equal", "-Wundef")
    # prefixes that extend each other: before the __ of internal names, a's A_MU_PSI (its
    # leakage constant) was a_mu's A_MU_PSI (its psi) and -Werror refused the redefinition
    sets = {"a": presets.get("tuned-case1")}
    sets.update({q: presets.get(name) for q, name in (("a_mu", "pid"), ("a_u", "adrc"))})
    sets["a_mu_psi"] = presets.get("sta")
    for k, (prefix, p) in enumerate(sets.items()):  # delays 0, 1, 2, 0: the queue compiles too
        (tmp_path / f"{prefix}_controller.h").write_text(
            c_code.header(p, TC, u_max=5.0, prefix=prefix, delay=k % 3)
        )
    calls = "\n".join(
        f"    {{ {q}_controller c; {q.upper()}_REAL y[2] = {{0.5, -1.5}}; {q}_init(&c, y);\n"
        f'      printf("%.17g\\n", (double){q}_step(&c, y)); }}'
        for q in sets
    )
    includes = "".join(f'#include "{q}_controller.h"\n' for q in sets)
    (tmp_path / "main.c").write_text(
        f"#include <stdio.h>\n{includes}int main(void) {{\n{calls}\n    return 0;\n}}\n"
    )
    for compiler in compilers():
        for use_float in (0, 1):
            defines = [f"-D{q.upper()}_USE_FLOAT={use_float}" for q in sets]
            exe = tmp_path / f"main{use_float}"
            cmd = [
                compiler,
                *CFLAGS,
                *strict,
                *defines,
                "-I",
                str(tmp_path),
                str(tmp_path / "main.c"),
            ]
            done = subprocess.run([*cmd, "-o", str(exe), "-lm"], capture_output=True, text=True)
            assert done.returncode == 0 and done.stderr == "", done.stderr
            values = [float(v) for v in subprocess.check_output([str(exe)], text=True).split()]
            for value, p in zip(values, sets.values()):
                ctl = Controller(p, TC, 5.0, dtype=np.float32 if use_float else np.float64)
                ctl.reset([0.5, -1.5])
                assert value == pytest.approx(
                    ctl.step([0.5, -1.5]), rel=1e-5 if use_float else 1e-12
                )
    # sign(0) = 0 in C too: on the surface s = 0 the control is v and v stays
    write_export(tmp_path / "sta", presets.get("sta"), TC, options=SimOptions(t1=1.0))
    c = CController(tmp_path / "sta")
    c.reset([0.0, 0.0])
    assert c.step([0.0, 0.0]) == 0.0 and c.state.v == 0.0
    c.step([0.1, 0.0])
    v = c.state.v
    assert c.step([1.0, -float(presets.get("sta").gains["c1"])]) == v and c.state.v == v


@needs_cc
def test_cli_export_and_check_a_baseline_double_and_float(tmp_path, capsys):
    out = str(tmp_path / "adrc")
    argv = ["export", "--preset", "adrc", "--control-period", "0.01", "--u-max", "5", "--t1", "5"]
    rc, stdout, err = run_cli([*argv, "--prefix", "eso", "--out", out], capsys)
    assert rc == 0, err
    assert "eso_controller.h" in os.listdir(out)
    manifest = json.loads(open(os.path.join(out, "export.json")).read())
    assert manifest["controller"] == "adrc" and manifest["state_columns"] == [
        "zhat_1",
        "zhat_2",
        "zhat_3",
    ]
    for real, tolerance in (("double", 1e-9), ("float", 1e-4)):
        rc, stdout, err = run_cli(
            ["export", "--check", out, "--real", real, "--steps", "2000"], capsys
        )
        assert rc == 0, err
        found = re.search(r"max relative difference (\S+) \(u\), (\S+) \(state\)", stdout)
        assert found and max(float(found[1]), float(found[2])) <= tolerance, stdout


# --- slow: an export for a rig's delay ------------------------------------------------------

#: (preset, x0, limit, whether its export also writes and checks the FMU: one wrapper for
#: every controller, so one law here and the rig's CLI test below)
DELAY_KINDS = {
    "tuned-case1": ([2.0, -2.0], 5.0, True),
    "pid": (None, 20.0, False),
    "adrc": (None, 20.0, False),
    "sta": (None, 20.0, False),
}


@pytest.mark.parametrize("kind", sorted(DELAY_KINDS))
def test_an_export_with_a_delay_reproduces_the_jax_loop_and_passes_its_check(kind, tmp_path):
    """Delay 1, the paper's law and every baseline: the numpy Controller replays the golden
    runs (the command sent and the one acting) to 1e-12, the header passes --check in double
    (and float, with the FMU, where it has one), and the C controller closed with the plant
    through the rig's delay reproduces the JAX run."""
    from fxt_jax.export.check import CController, check_export

    x0, u_max, with_fmu = DELAY_KINDS[kind]
    p = presets.get(kind) if x0 is None else presets.get(kind).replace(x0=np.asarray(x0))
    rig = Rig(delay=1)
    done = write_export(tmp_path / kind, p, TC, u_max=u_max, options=SHORT, fmu=with_fmu, rig=rig)
    assert done.manifest["rig"]["delay"] == 1 and any(r.saturated.any() for r in done.runs)
    for run in done.runs:
        ctl = Controller(p, TC, u_max, delay=1)
        sent, states, flags = replay(ctl, run.y)
        acting = np.concatenate([[0.0], sent[:-1]])  # what the controller counts on
        assert max_norm_rel(sent, run.u) < 1e-12 and max_norm_rel(acting, run.u_acting) < 1e-12
        np.testing.assert_array_equal(flags, run.saturated)
        for name, values in run.state.items():
            got = np.asarray([getattr(s, name, None) for s in states], float)
            if name != "theta_norm":
                assert max_norm_rel(got, values) < 1e-11, name
    for real, tolerance in (("double", 1e-9), ("float", 1e-4))[: 2 if with_fmu else 1]:
        result = check_export(tmp_path / kind, real, timing=False, fmu=real == "double")
        assert result.test.passed and result.test.delay == 1, result.test.line
        assert max(result.test.max_rel_u, result.test.max_rel_state) <= tolerance
        if with_fmu and real == "double":
            assert_fmu_checked(result, tolerance)
    traj, _ = golden.sampled_run(p, TC, u_max, options=SHORT, rig=rig)
    loop = close_loop(CController(tmp_path / kind), p, TC, SHORT, rig)
    assert loop.status == done.runs[0].summary["status"]
    assert max_norm_rel(loop.u, np.asarray(traj.u)) <= 1e-9


@needs_cc
def test_cli_export_for_a_rig_scenario_and_a_check_that_holds_it_to_its_delay(tmp_path, capsys):
    """--scenario robust-arm-rig: the delay, the encoder and the lag (a range: its upper end)
    from the scenario, said on stderr with what is not used; --check passes (the FMU closed
    with the plant through the rig too); a header whose delay is not the manifest's fails."""
    out = str(tmp_path / "rig")
    argv = ["export", "--preset", "tuned-case1", "--scenario", "robust-arm-rig", "--t1", "5"]
    rc, stdout, err = run_cli([*argv, "--fmu", "--out", out], capsys)
    assert rc == 0, err
    assert "delay: 1 control period: fxt_step returns the command to send now" in stdout
    assert "disturbance_scale" in err and "the golden runs take 0.01 s, the upper end" in err
    manifest = json.loads(open(os.path.join(out, "export.json")).read())
    assert manifest["rig"] == Rig(1, (2 * np.pi / 4096, 0.0), 0.01).as_dict()
    assert manifest["u_max"] == 20.0 and manifest["control_period"] == 0.01
    x0 = np.asarray(manifest["runs"][0]["x0"])
    np.testing.assert_array_equal(x0, Rig(quantization=(2 * np.pi / 4096, 0.0)).measured(x0))
    rc, stdout, err = run_cli(["export", "--check", out, "--steps", "1000"], capsys)
    assert rc == 0 and stdout.count(": pass") == 3, stdout + err
    assert "golden test (delay 1 period: u sent, u_acting): " in stdout, stdout
    header = os.path.join(out, "fxt_controller.h")
    text = open(header).read().replace("#define FXT_DELAY 1 ", "#define FXT_DELAY 2 ")
    open(header, "w").write(text)
    rc, stdout, err = run_cli(["export", "--check", out], capsys)
    assert rc == 1 and "the header's delay is 2 periods (FXT_DELAY); export.json promises 1" in err
