"""`mjsoft validate`: the length plant meets its bound; JSON, plot and CLI errors."""

import json

import pytest

from mjsoft import load_arm
from mjsoft.cli import main
from mjsoft.validate import run_validation

KEYS = {"arm", "plant", "gravity", "samples", "tip_error_mm", "tip_error_pct_length"}


@pytest.mark.parametrize("name", ["sim3", "proto2"])
def test_length_plant_within_one_percent(name):
    r = run_validation(load_arm(name), plant="length", gravity=False, samples=4, seed=7)
    assert KEYS <= set(r)
    assert set(r["tip_error_mm"]) == {"mean", "p95", "max"}
    assert r["diverged"] == 0 and r["unsettled"] == 0
    assert r["tip_error_pct_length"]["p95"] <= 1.0
    assert r["body_error_pct_length"]["p95"] <= 1.0
    assert len(r["segment_end_error_mm"]) == load_arm(name).n_segments


def test_kinematic_plant_and_pressure_map_choice():
    r = run_validation("proto2", plant="kinematic", samples=5, seed=0)
    assert r["tip_error_pct_length"]["max"] < 0.5
    p = run_validation("proto2", plant="pressure", samples=2, seed=0, pressure_map="paper")
    c = run_validation("proto2", plant="pressure", samples=2, seed=0, pressure_map="calibrated")
    assert p["pressure_map"] == "paper" and c["pressure_map"] == "calibrated"
    assert c["tip_error_mm"]["mean"] < p["tip_error_mm"]["mean"]


def test_cli_json_and_plot(tmp_path, capsys):
    js, png = tmp_path / "v.json", tmp_path / "v.png"
    assert main(["validate", "--arm", "proto2", "--plant", "length", "--samples", "2", "--gravity", "on",
                 "--json", str(js), "--plot", str(png)]) == 0
    data = json.loads(js.read_text())
    assert KEYS <= set(data)
    assert data["gravity"] is True and "sag" in data and data["plant"] == "length"
    assert data["errors_include_gravity_sag"] is True
    assert png.stat().st_size > 10_000
    out = capsys.readouterr().out              # with gravity the offsets are called what they are
    assert "tip offset" in out and "the sag included, not model error" in out and "tip error" not in out
    assert main(["validate", "--arm", "proto2", "--plant", "length", "--samples", "2"]) == 0
    out = capsys.readouterr().out
    assert "tip error" in out and "sag included" not in out


def test_cli_bad_arm_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nsegments = 0\n')
    assert main(["validate", "--arm", str(bad), "--samples", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.toml" in err
    assert main(["validate", "--arm", str(tmp_path / "missing.toml")]) == 2
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main(["validate", "--arm", "proto2", "--links", "1"])
    assert info.value.code == 2 and "at least 2" in capsys.readouterr().err
