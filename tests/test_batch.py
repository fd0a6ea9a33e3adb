"""The pipeline contract: many inputs, --out-dir, --jobs, exit codes, determinism,
atomic outputs, stdout for data only, and a light start-up."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from quatanim.cli import main

from .conftest import ASSETS, ROOT, SAMPLES


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture
def anims(tmp_path: Path) -> Path:
    src = tmp_path / "anims"
    (src / "sub").mkdir(parents=True)
    shutil.copy(ASSETS / "Fox" / "Fox.glb", src / "fox.glb")
    shutil.copy(ASSETS / "BoxAnimated" / "BoxAnimated.glb", src / "sub" / "box.glb")
    shutil.copy(SAMPLES / "spin.csv", src / "spin.csv")
    return src


def test_out_dir_mirrors_names(tmp_path: Path, anims: Path):
    out = tmp_path / "build"
    result = run("resample", anims, "--out-dir", out, "--input-fps", "24")
    assert result.exit_code == 0, result.output
    written = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    assert written == ["fox.glb", "spin.glb", "sub/box.glb"]
    assert result.output.splitlines()[-1] == "3 files resampled: 3 ok, 0 failed"


def test_one_bad_file_does_not_stop_the_others(tmp_path: Path, anims: Path):
    (anims / "broken.glb").write_bytes(b"glTF\x02\x00\x00\x00")
    out = tmp_path / "build"
    result = run("resample", anims, "--out-dir", out, "--input-fps", "24")
    assert result.exit_code == 1
    assert f"Error: {anims / 'broken.glb'}: byte 0: truncated GLB" in result.output
    assert result.output.splitlines()[-1] == "4 files resampled: 3 ok, 1 failed"
    assert (out / "fox.glb").is_file() and not (out / "broken.glb").exists()
    (anims / "broken.glb").unlink()


def test_jobs_2_gives_the_same_bytes_as_jobs_1(tmp_path: Path, anims: Path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert run("resample", anims, "--out-dir", a, "--jobs", "1", "--input-fps", "24").exit_code == 0
    assert run("resample", anims, "--out-dir", b, "--jobs", "2", "--input-fps", "24").exit_code == 0
    for path in a.rglob("*.glb"):
        assert path.read_bytes() == (b / path.relative_to(a)).read_bytes(), path


def test_glob_inputs_and_convert_batch(tmp_path: Path):
    out = tmp_path / "glb"
    result = run(
        "convert", str(SAMPLES / "*.csv"), "--out-dir", out, "--fps", "24", "--order", "zxy"
    )
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["arm.glb", "spin.glb", "walk.glb"]


def test_o_with_many_inputs_is_a_usage_error(tmp_path: Path, anims: Path):
    result = run("resample", anims, "-o", tmp_path / "x.glb")
    assert result.exit_code == 2
    assert "-o/--output names one file but there are 3 inputs; use --out-dir" in result.output


def test_batch_report_lists_every_file(tmp_path: Path, anims: Path):
    report = tmp_path / "report.json"
    result = run(
        "resample", anims, "--out-dir", tmp_path / "b", "--report", report, "--input-fps", "24"
    )
    assert result.exit_code == 0
    doc = json.loads(report.read_text())
    assert [Path(f["input"]).name for f in doc["files"]] == ["fox.glb", "spin.csv", "box.glb"]


def test_in_place_is_required_to_overwrite(tmp_path: Path):
    src = tmp_path / "box.glb"
    shutil.copy(ASSETS / "BoxAnimated" / "BoxAnimated.glb", src)
    before = src.read_bytes()
    result = run("resample", src, "-o", src)
    assert result.exit_code == 1 and src.read_bytes() == before
    assert run("resample", src, "-o", src, "--in-place").exit_code == 0
    assert src.read_bytes() != before


def test_atomic_write_leaves_nothing_on_failure(tmp_path: Path, monkeypatch):
    import quatanim.io.atomic as atomic

    def fail(src, dst):
        raise OSError(28, "No space left on device", dst)

    monkeypatch.setattr(atomic.os, "replace", fail)
    out = tmp_path / "out.gltf"
    result = run("convert", SAMPLES / "arm.csv", "-o", out)
    assert result.exit_code == 1
    # Named as the file being written (the .bin goes first), not as its temporary.
    assert (
        result.output == f"Error: {tmp_path / 'out.bin'}: cannot write: No space left on device\n"
    )
    assert list(tmp_path.iterdir()) == []  # neither the .gltf, the .bin, nor a temp file


def test_stdout_carries_data_only(tmp_path: Path):
    """info/validate print data on stdout; summaries and notes go to stderr."""
    exe = ROOT / ".venv" / "bin" / "quatanim"
    proc = subprocess.run(
        [str(exe), "info", str(ASSETS / "Fox" / "Fox.glb"), "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    json.loads(proc.stdout)
    assert proc.stderr == ""
    out = tmp_path / "walk.glb"
    proc = subprocess.run(
        [str(exe), "convert", str(SAMPLES / "walk.csv"), "-o", str(out)],
        capture_output=True,
        text=True,
        check=True,
    )
    assert proc.stdout == "" and "walk.csv -> " in proc.stderr
    proc = subprocess.run(
        [str(exe), "-q", "convert", str(SAMPLES / "walk.csv"), "-o", str(out)],
        capture_output=True,
        text=True,
        check=True,
    )
    assert proc.stdout == "" and proc.stderr == ""


@pytest.mark.parametrize("args", [["--version"], ["validate", "CSV"], ["info", "CSV"]])
def test_start_up_does_not_import_heavy_modules(args):
    csv = str(SAMPLES / "spin.csv")
    argv = [a if a != "CSV" else csv for a in args] + (
        ["--input-fps", "24"] if "CSV" in args else []
    )
    code = (
        "import sys; from quatanim.cli import main\n"
        f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
        "heavy = [m for m in ('trimesh', 'matplotlib', 'pygltflib', 'numba', 'scipy')"
        " if m in sys.modules]\nprint('HEAVY:' + ','.join(heavy))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert proc.stdout.strip().splitlines()[-1] == "HEAVY:", proc.stdout


def test_progress_bar_only_when_asked(capsys):
    from quatanim.batch import Job, run_jobs

    jobs = [Job(f"f{i}.glb") for i in range(3)]
    run_jobs(lambda job: job.input, jobs, progress=False)
    assert capsys.readouterr().err == ""
    outcomes = run_jobs(lambda job: job.input, jobs, progress=True)
    err = capsys.readouterr().err
    assert "3/3 f2.glb" in err and err.endswith("\r")
    assert [o.value for o in outcomes] == ["f0.glb", "f1.glb", "f2.glb"]


def test_single_output_folder_must_exist(tmp_path: Path):
    out = tmp_path / "missing" / "walk.glb"
    result = run("convert", SAMPLES / "walk.csv", "-o", out)
    assert result.exit_code == 1
    assert result.output.endswith(f"Error: {out}: output folder {out.parent} does not exist\n")
    assert not out.parent.exists()


def test_resample_loads_only_what_it_needs(tmp_path: Path):
    """resample runs on numpy and the C kernels: no scipy, numba, trimesh or matplotlib."""
    out = tmp_path / "box.glb"
    code = (
        "import sys; from quatanim.cli import main\n"
        f"try:\n    main(['-q', 'resample', {str(ASSETS / 'BoxAnimated' / 'BoxAnimated.glb')!r},"
        f" '-o', {str(out)!r}])\nexcept SystemExit as e:\n    assert e.code in (0, None)\n"
        "print('LOADED:', [m for m in ('scipy', 'numba', 'trimesh', 'matplotlib')"
        " if m in sys.modules])\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "LOADED: []"
    assert out.is_file()


def test_an_out_dir_inside_the_input_folder_is_no_input(tmp_path: Path):
    """`resample assets/ --out-dir assets/build`: the outputs of a first run are not read
    back as inputs by the next (they were: resampled again, overwritten while being inputs,
    and written one build/ deeper each run)."""
    src = tmp_path / "assets"
    src.mkdir()
    shutil.copy(ASSETS / "Fox" / "Fox.glb", src / "Fox.glb")
    build = src / "build"
    assert run("convert", src, "--out-dir", build, "-q").exit_code == 0
    first = (build / "Fox.glb").read_bytes()
    result = run("resample", src, "--out-dir", build, "--tolerance", "5")
    assert result.exit_code == 0, result.output
    assert result.output.count(".glb -> ") == 1
    assert sorted(p.relative_to(src).as_posix() for p in src.rglob("*.glb")) == [
        "Fox.glb",
        "build/Fox.glb",
    ]
    assert (build / "Fox.glb").read_bytes() != first  # the resampled one


def test_empty_folders_and_stray_ext_are_errors(tmp_path: Path):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("no animation here")
    for command in (["convert", empty, "--out-dir", tmp_path / "o"], ["validate", empty]):
        result = run(*command)
        assert result.exit_code in (1, 2)
        assert f"Error: {empty}: no .glb, .gltf, .csv or .bvh file in this folder" in result.output
    stray = run("convert", SAMPLES / "walk.csv", "--ext", ".csv", "-o", tmp_path / "x.glb")
    assert stray.exit_code == 2
    assert "--ext names the output type of --out-dir" in stray.output
    assert not (tmp_path / "x.glb").exists()


def test_the_same_file_spelled_twice_is_one_input(tmp_path: Path):
    walk = SAMPLES / "walk.csv"
    again = Path(str(walk.parent / ".." / walk.parent.name / walk.name))
    result = run("convert", walk, again, "--out-dir", tmp_path / "o")
    assert result.exit_code == 0, result.output
    assert [p.name for p in (tmp_path / "o").iterdir()] == ["walk.glb"]


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_a_failed_file_leaves_no_empty_output_folder(tmp_path: Path, jobs: str):
    src = tmp_path / "in"
    (src / "bad").mkdir(parents=True)
    (src / "good").mkdir()
    (src / "bad" / "broken.csv").write_text("time,qx,qy,qz,qw\n0,0,0,0\n")
    shutil.copy(SAMPLES / "arm.csv", src / "good" / "arm.csv")
    out = tmp_path / "out"
    result = run("convert", src, "--out-dir", out, "--jobs", jobs)
    assert result.exit_code == 1
    assert (out / "good" / "arm.glb").exists()
    assert not (out / "bad").exists()
