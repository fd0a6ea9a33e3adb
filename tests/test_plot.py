"""`quatanim plot`: images written, deterministic, options honoured, clear error without
matplotlib."""

from __future__ import annotations

import builtins
from pathlib import Path

import pytest
from click.testing import CliRunner

from quatanim.cli import main

from .conftest import ASSETS

FOX = ASSETS / "Fox" / "Fox.glb"


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def test_png_per_animation_with_compare(tmp_path: Path):
    src = ASSETS / "InterpolationTest" / "InterpolationTest.noimage.gltf"
    small = tmp_path / "it.glb"
    assert run("resample", src, "-o", small).exit_code == 0
    result = run("plot", src, "--compare", small, "-o", tmp_path / "it.png")
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    # One figure per animation that has a rotation channel.
    assert names == [
        "it-CubicSpline_Rotation.png",
        "it-Linear_Rotation.png",
        "it-Step_Rotation.png",
    ]
    for name in names:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_svg_single_channel_is_deterministic(tmp_path: Path):
    a, b = tmp_path / "a.svg", tmp_path / "b.svg"
    for out in (a, b):
        result = run("plot", FOX, "--animation", "Walk", "--channel", "b_Head_05", "-o", out)
        assert result.exit_code == 0, result.output
    text = a.read_text()
    assert text.startswith("<?xml") and "b_Head_05" in text and "b_Neck_04" not in text
    assert a.read_bytes() == b.read_bytes()


def test_unknown_channel_and_type(tmp_path: Path):
    result = run("plot", FOX, "--channel", "nope", "-o", tmp_path / "x.png", "--animation", "Walk")
    assert result.exit_code == 1
    assert result.output == f"Error: {FOX}: animation 'Walk' has no rotation channel named 'nope'\n"
    other = ASSETS / "CesiumMan" / "CesiumMan.glb"
    result = run("plot", FOX, "--compare", other, "-o", tmp_path / "x.png")
    assert result.exit_code == 1
    assert result.output == (
        f"Error: {FOX}: {other} has no rotation channel of the same animation and node name as "
        "this file's; expected the file it was made from or made into\n"
    )
    assert list(tmp_path.iterdir()) == []
    result = run("plot", FOX, "-o", tmp_path / "x.jpg")  # an option's value: a usage error
    assert result.exit_code == 2
    assert result.output.endswith(
        f"\nError: {tmp_path / 'x.jpg'}: unknown image type .jpg; expected .png or .svg\n"
    )
    assert list(tmp_path.iterdir()) == []


def test_missing_matplotlib_is_one_line(tmp_path: Path, monkeypatch):
    real_import = builtins.__import__

    def no_matplotlib(name, *args, **kwargs):
        if name == "matplotlib" or name.startswith("matplotlib."):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_matplotlib)
    result = run("plot", FOX, "-o", tmp_path / "x.png")
    assert result.exit_code == 1
    assert result.output == (
        "Error: plotting needs matplotlib, which is not installed: pip install 'quatanim[plot]'\n"
    )


@pytest.mark.parametrize("fmt", ["png", "svg"])
def test_plot_csv_input(tmp_path: Path, fmt: str):
    from .conftest import SAMPLES

    out = tmp_path / f"walk.{fmt}"
    assert run("plot", SAMPLES / "walk.csv", "-o", out, "--order", "zxy").exit_code == 0
    assert out.stat().st_size > 1000
