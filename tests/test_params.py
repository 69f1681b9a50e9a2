"""Parameter sets: JSON round trip, validation messages, overrides, presets as printed."""

import json

import numpy as np
import pytest

from fxt_jax.cli.common import apply_overrides
from fxt_jax.io.files import write_atomic
from fxt_jax.params import files as paramfile
from fxt_jax.params import paramset as fp
from fxt_jax.params import presets, schema


def test_presets_are_the_paper_as_printed():
    p1, p2 = presets.get("paper-case1"), presets.get("paper-case2")
    assert (float(p1.psi), float(p1.ell), float(p1.mu), float(p1.b), float(p1.beta)) == (
        1 / 16,
        0.5,
        16.0,
        -2 / 7,
        1.1,
    )
    assert (
        list(p1.x0) == [0.5, -1.5] and float(p1.chi_hat0) == 0.04 and list(p1.delta) == [2.0, 2.0]
    )
    assert (float(p2.ell), float(p2.b), float(p2.chi_hat0)) == (0.4, -2 / 5, 0.02) and list(
        p2.x0
    ) == [-0.5, 1.5]
    for p in (p1, p2):
        assert list(p.observer_damping) == [0.0, 0.0] and list(p.gamma) == [1.0, 1.0]
        assert list(p.psi_hat0) == [0.0, 0.0]
    damped = presets.get("paper-case1-damped")
    np.testing.assert_allclose(damped.observer_damping, 2 * np.sqrt(2.0))
    np.testing.assert_allclose(
        fp.with_damped_observer(p1).observer_damping, damped.observer_damping
    )


@pytest.mark.parametrize("name", list(presets.PRESETS))
def test_json_round_trip(tmp_path, name):
    p = presets.get(name)
    path = tmp_path / "p.json"
    paramfile.save_json(p, path, provenance={"from": name})
    q, raw = paramfile.load_json(path)
    assert raw["provenance"] == {"from": name}
    assert schema.to_dict(q) == schema.to_dict(p)


BAD = [
    ({"b": -0.6}, "b = -0.6 is out of range"),
    ({"b": 0.1}, "-1/n < b < 0"),
    ({"beta": 1.0}, "beta > 1"),
    ({"psi": 0.0}, "psi > 0"),
    ({"psi": -1}, "psi = -1"),
    ({"ell": "x"}, "ell: expected a number"),
    ({"gamma": [1.0]}, "gamma: expected 2 values"),
    ({"delta": [1.0, -2.0]}, r"delta\[1\]"),
    ({"observer_damping": [0.0, -0.1]}, "observer_damping"),
    ({"controller": "lqr"}, "controller = 'lqr'"),
    ({"plant": "cartpole"}, "plant = 'cartpole'"),
    ({"x0": [0.0, float("nan")]}, "must be finite"),
    ({"fuzzy": {"centers": [0.0], "width": 0.0, "rules": "shared"}}, "fuzzy.width"),
    ({"fuzzy": {"centers": [0.0], "width": 1.0, "rules": "diag"}}, "fuzzy.rules"),
    ({"schema": 7}, "schema"),
    ({"unknown_key": 1}, "unknown key"),
    ({"plant_constants": {"N": -1.0}}, "plant_constants.N"),
    ({"plant_constants": {"Q": 1.0}}, "plant_constants.Q"),
]


@pytest.mark.parametrize("change,message", BAD)
def test_invalid_values_name_key_value_and_range(change, message):
    d = presets.as_dict("paper-case1")
    d.update(change)
    with pytest.raises(fp.ParamError, match=message):
        schema.from_dict(d)


def test_missing_key_is_named():
    d = presets.as_dict("paper-case1")
    del d["mu"]
    with pytest.raises(fp.ParamError, match="missing key.*mu"):
        schema.from_dict(d)


def test_overrides_scalars_lists_and_nested():
    d = apply_overrides(
        presets.as_dict("paper-case1"),
        [
            "psi=0.1",
            "observer_damping=2,2",
            "fuzzy.width=1.5",
            "plant_constants.m=1.2",
            "controller=finite-time",
        ],
    )
    p = schema.from_dict(d)
    assert float(p.psi) == 0.1 and list(p.observer_damping) == [2.0, 2.0] and float(p.width) == 1.5
    assert float(p.plant_constants["m"]) == 1.2 and p.controller == "finite-time"
    for bad, msg in (
        (["psi"], "KEY=VALUE"),
        (["nope=1"], "unknown key"),
        (["gamma=a,b"], "comma-separated"),
    ):
        with pytest.raises(fp.ParamError, match=msg):
            apply_overrides(presets.as_dict("paper-case1"), bad)


def test_load_json_errors(tmp_path):
    with pytest.raises(fp.ParamError, match="cannot read"):
        paramfile.load_json(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(fp.ParamError, match="not valid JSON"):
        paramfile.load_json(bad)
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps({**presets.as_dict("paper-case1"), "b": -0.9}))
    with pytest.raises(fp.ParamError, match="wrong.json: b = -0.9"):
        paramfile.load_json(wrong)


def test_write_atomic_refuses_overwrite_without_force(tmp_path):
    path = tmp_path / "x.json"
    write_atomic(path, "1")
    with pytest.raises(FileExistsError, match="--force"):
        write_atomic(path, "2", force=False)
    assert path.read_text() == "1"
