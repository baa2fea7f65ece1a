"""`cargo xtask package` run again, as a user runs it: with nothing changed it takes the
identified models and the designed controllers from its cache (packager/src/design_cache.rs,
whose key is unit-tested there: a change of the code or of any input file changes it) and
writes every FMU and SSP, and every FMI 3.0 twin, with the same bytes as the suite's own
run into dist/; `--fresh`
identifies and designs again, and gives the same bytes too (the computation is
deterministic: fixed seeds)."""

import subprocess

from conftest import DIST, ROOT


def package(out, *extra):
    run = subprocess.run(["cargo", "xtask", "package", "--dist", str(out), *extra], cwd=ROOT, capture_output=True, text=True, timeout=1800)
    assert run.returncode == 0, run.stdout + run.stderr
    return run.stdout


def assert_same_files(folder):
    """The FMUs and SSPs of `folder`, and its FMI 3.0 twins in fmi3/, are dist's, byte for byte."""
    for ours, theirs in ((folder, DIST), (folder / "fmi3", DIST / "fmi3")):
        shipped = sorted(p.name for p in theirs.iterdir() if p.suffix in (".fmu", ".ssp"))
        assert len(shipped) >= 10, shipped
        assert sorted(p.name for p in ours.iterdir() if p.suffix in (".fmu", ".ssp")) == shipped
        for name in shipped:
            assert (ours / name).read_bytes() == (theirs / name).read_bytes(), name


def test_with_nothing_changed_the_designs_come_from_the_cache_with_the_same_bytes(tmp_path):
    output = package(tmp_path / "again")
    assert "from the cache" in output and "identifying" not in output, output
    assert_same_files(tmp_path / "again")


def test_fresh_identifies_and_designs_again_to_the_same_bytes(tmp_path):
    output = package(tmp_path / "fresh", "--fresh")
    assert "identifying the heating plant and designing the controllers" in output, output
    assert_same_files(tmp_path / "fresh")


def test_cargo_xtask_venv_leaves_a_venv_that_has_the_pinned_requirements_as_it_is():
    # The suite runs in the .venv `cargo xtask test` made; `cargo xtask venv` finds it holding
    # exactly the pinned requirements, installs nothing, and prints its Python.
    run = subprocess.run(["cargo", "xtask", "venv"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert run.stdout == f"{ROOT / '.venv' / 'bin' / 'python'}\n", run.stdout
    assert "==>" not in run.stdout + run.stderr
    assert (ROOT / ".venv" / "installed-requirements.txt").read_text() == (ROOT / "tests" / "python" / "requirements.txt").read_text()
