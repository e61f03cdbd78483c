"""The validation suite (validation/<case>/, ``warp-sphdem validate``): every case folder is complete, the
ci-sized cases pass against their references within their tolerances on the CPU, and bad input exits 2
with one line and writes nothing. The coarse-only cases (permeameter, ground-collapse) run with
``warp-sphdem validate``, not here."""

import json

import pytest

from warp_sphdem.validate import case_dir, case_names, load_case, run_case

CASES = ["bridge-force", "dam-break", "dry-discharge", "dry-repose", "ground-collapse", "hydrostatic", "permeameter",
         "restitution", "settling-grain", "slope", "wet-column", "wet-discharge"]
CI_CASES = ["dam-break", "hydrostatic", "restitution", "slope", "dry-repose", "wet-column", "bridge-force",
            "settling-grain", "dry-discharge", "wet-discharge"]
# checks that fail today, as validation/README.md reports them: each must keep failing until it is fixed
# (then it leaves this list and the README's table changes with it)
KNOWN_FAILURES = {("dry-repose", "angle_of_repose_deg (surface fit)")}


def test_every_case_folder_is_complete():
    assert case_names() == CASES
    for name in CASES:
        mod = load_case(name)
        assert mod.NAME == name
        assert mod.DEFAULT_CPU in mod.RESOLUTIONS and mod.DEFAULT_GPU in mod.RESOLUTIONS
        readme = (case_dir() / name / "README.md").read_text()
        assert "Tolerance" in readme and "Reference" in readme and f"warp-sphdem validate {name}" in readme


@pytest.fixture(scope="module")
def ci_results():
    return {name: run_case(load_case(name), "ci", "cpu") for name in CI_CASES}


@pytest.mark.parametrize("name", CI_CASES)
def test_ci_case_passes_against_its_reference(ci_results, name):
    r = ci_results[name]
    assert not r.error, r.error
    assert r.checks
    for c in r.checks:
        if (name, c.quantity) in KNOWN_FAILURES:
            assert not c.passed, f"{name}: '{c.quantity}' passes now: remove it from KNOWN_FAILURES and the README"
        else:
            assert c.passed, (f"{name}: {c.quantity}: measured {c.measured}, reference {c.reference}, "
                              f"tolerance {c.tolerance_text()}")


def test_unknown_case_exits_2_with_one_line_and_writes_nothing(tmp_path, monkeypatch, capsys):
    from warp_sphdem.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["validate", "slope", "no-such-case", "--device", "cpu"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'no-such-case'" in err[0] and "allowed: bridge-force, dam-break" in err[0]
    assert list(tmp_path.iterdir()) == []
    # a named case without the asked resolution, and a bad device: bad input too
    assert main(["validate", "permeameter", "--resolution", "ci", "--device", "cpu"]) == 2
    assert "permeameter" in capsys.readouterr().err and list(tmp_path.iterdir()) == []
    assert main(["validate", "slope", "--device", "gpu7"]) == 2
    assert list(tmp_path.iterdir()) == []


def test_validate_writes_results_and_exit_code(tmp_path, monkeypatch, capsys):
    from warp_sphdem.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["validate", "slope", "--device", "cpu"]) == 0
    doc = json.loads((tmp_path / "validation" / "results-cpu.json").read_text())
    assert doc["device"] == "cpu" and doc["passed"] is True
    (case,) = doc["cases"]
    assert case["case"] == "slope" and case["resolution"] == "ci" and len(case["checks"]) == 4
    assert all(c["passed"] for c in case["checks"])
    out = capsys.readouterr().out
    assert "slope (ci" in out and "PASS" in out and "1 of 1 cases passed" in out
