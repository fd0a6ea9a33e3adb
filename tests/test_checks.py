"""The rules in quatanim.checks, written once: checked against naive definitions and
independent references, and shown to be the same rule in the readers, `validate` and `info`."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from quatanim import checks
from quatanim.cli import main
from quatanim.errors import InputError, OptionError
from quatanim.io.csv_read import CsvOptions
from quatanim.io.gltf_doc import load_gltf
from quatanim.io.gltf_read import read_clips, read_clips_collecting, read_hierarchy
from quatanim.model import Track
from quatanim.resample import ResampleOptions
from quatanim.retime import RetimeOptions

from .conftest import ASSETS
from .test_validate import write_gltf


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


# -- key times ------------------------------------------------------------------------------
@given(
    st.lists(
        st.one_of(
            st.floats(-2, 1e6, allow_nan=False),
            st.sampled_from([0.0, 1.0, 1.0 + 1e-9, math.inf, math.nan, -0.0]),
        ),
        min_size=1,
        max_size=8,
    )
)
def test_time_rules_match_their_naive_definitions(values: list[float]):
    times = np.array(values)
    codes = {p.code: p.key for p in checks.time_problems(times)}
    finite = all(math.isfinite(v) for v in values)
    if not finite:
        assert set(codes) == {"VALUE_NOT_FINITE"}
        assert codes["VALUE_NOT_FINITE"] == next(
            i for i, v in enumerate(values) if not math.isfinite(v)
        )
        return
    assert ("TIME_NEGATIVE" in codes) == (values[0] < 0)
    back = [i for i in range(1, len(values)) if not values[i] > values[i - 1]]
    assert codes.get("TIME_NOT_INCREASING") == (back[0] if back else None)
    f32 = [float(np.float32(v)) for v in values]
    merged = [i for i in range(1, len(f32)) if not f32[i] > f32[i - 1]]
    expected = merged[0] if merged and not back else None
    assert codes.get("TIME_DUPLICATE_FLOAT32") == expected


# -- node hierarchy -----------------------------------------------------------------------
def _naive_hierarchy(children: list[list[int]]) -> tuple[bool, bool, bool]:
    """(a child index is missing, a node has two parents, the graph has a cycle) by brute
    force: follow every path from every node for len(nodes) steps."""
    n = len(children)
    missing = any(not 0 <= c < n for cs in children for c in cs)
    listed = [c for cs in children for c in cs if 0 <= c < n]
    multiple = len(listed) != len(set(listed))
    cycle = False
    for start in range(n):
        frontier = {start}
        for _ in range(n):
            frontier = {c for node in frontier for c in children[node] if 0 <= c < n}
            if start in frontier:
                cycle = True
    return missing, multiple, cycle


@given(
    st.integers(1, 7).flatmap(
        lambda n: st.lists(st.lists(st.integers(-1, n), max_size=3), min_size=n, max_size=n)
    )
)
def test_node_rules_match_a_brute_force_walk(children: list[list[int]]):
    nodes = [{"children": cs} if cs else {} for cs in children]
    codes = {p.code for p in checks.node_problems(nodes)}
    missing, multiple, cycle = _naive_hierarchy(children)
    assert ("NODE_CHILD_MISSING" in codes) == missing
    assert ("NODE_PARENT_MULTIPLE" in codes) == multiple
    assert ("NODE_LOOP" in codes) == cycle


def _loop_gltf(tmp_path: Path) -> Path:
    def change(doc):
        doc["nodes"] = [
            {"name": "a", "children": [1]},
            {"name": "b", "children": [2]},
            {"children": [1]},
        ]

    return write_gltf(tmp_path, change, name="loop.gltf")


@pytest.mark.gltf_invalid_ok
def test_node_loop_is_found_by_validate_and_by_the_khronos_validator(tmp_path, gltf_validator):
    path = _loop_gltf(tmp_path)
    result = run("validate", path, "--format", "json")
    assert result.exit_code == 1
    findings = json.loads(result.output)["files"][0]["findings"]
    loop = [f for f in findings if f["code"] == "NODE_LOOP"]
    assert len(loop) == 1
    assert loop[0]["pointer"] in {f"/nodes/{i}/children/0" for i in range(3)}
    assert "form a cycle" in loop[0]["message"]
    khronos = {(m["code"], m.get("pointer")) for m in gltf_validator.report(path)["messages"]}
    assert "NODE_LOOP" in {code for code, _ in khronos}
    # Node 1 listed by nodes 0 and 2: the Khronos validator's NODE_PARENT_OVERRIDE, here.
    multiple = [f["pointer"] for f in findings if f["code"] == "NODE_PARENT_MULTIPLE"]
    assert multiple == ["/nodes/2/children/0"]
    assert ("NODE_PARENT_OVERRIDE", "/nodes/2/children/0") in khronos


@pytest.mark.gltf_invalid_ok
def test_commands_that_need_the_hierarchy_stop_at_a_loop(tmp_path):
    doc = load_gltf(_loop_gltf(tmp_path))
    with pytest.raises(InputError) as info:
        read_hierarchy(doc)
    assert info.value.code in ("NODE_LOOP", "NODE_PARENT_MULTIPLE")
    assert str(info.value).startswith(f"{doc.path}: /nodes/")
    assert "\n" not in str(info.value)


def test_hierarchy_of_a_real_asset():
    doc = load_gltf(ASSETS / "Fox" / "Fox.glb")
    parents = read_hierarchy(doc)
    nodes = doc.json["nodes"]
    for i, node in enumerate(nodes):
        for child in node.get("children", []):
            assert parents[child] == i
    assert sum(p is None for p in parents) >= 1


# -- one rule, three callers ----------------------------------------------------------------
@pytest.mark.gltf_invalid_ok
def test_reader_raises_the_first_problem_validate_collects_them_all(tmp_path: Path):
    def change(doc):
        anim = doc["animations"][0]
        anim["channels"].append({"sampler": 5, "target": {"node": 0, "path": "scale"}})
        anim["channels"].append({"sampler": 0, "target": {"node": 7, "path": "translation"}})

    path = write_gltf(tmp_path, change)
    doc = load_gltf(path)
    with pytest.raises(InputError) as first:
        read_clips(doc)
    clips, found = read_clips_collecting(doc)
    codes = [f.problem.code for f in found]
    assert codes == ["SAMPLER_MISSING", "TARGET_NODE_MISSING"]
    assert first.value.code == "SAMPLER_MISSING"
    assert str(first.value) == f"{path}: {found[0].pointer}: {found[0].problem.message}"
    assert [t.path for t in clips[0].tracks] == ["rotation"]  # the readable channel
    result = run("validate", path, "--format", "json")
    reported = [f["code"] for f in json.loads(result.output)["files"][0]["findings"]]
    assert reported[:2] == ["SAMPLER_MISSING", "TARGET_NODE_MISSING"]


def test_linear_angular_speed_matches_scipy():
    rng = np.random.default_rng(3)
    q = Rotation.random(12, random_state=4).as_quat()
    times = np.cumsum(rng.uniform(0.01, 0.5, 12))
    segments, speeds = checks.angular_speeds(Track("n", "rotation", times, q))
    r = Rotation.from_quat(q)
    expected = (r[:-1].inv() * r[1:]).magnitude() / np.diff(times)
    np.testing.assert_allclose(speeds, expected, rtol=1e-9)
    assert list(segments) == list(range(11))


def test_info_and_validate_measure_cubic_speed_the_same_way(tmp_path: Path):
    """CUBICSPLINE speed is measured on the curve for both (validate used to go key to key)."""
    src = ASSETS / "InterpolationTest" / "InterpolationTest.noimage.gltf"
    info = json.loads(run("info", src, "--json").output)
    cubic = next(
        ch
        for anim in info["animations"]
        for ch in anim["channels"]
        if ch["path"] == "rotation" and ch["interpolation"] == "CUBICSPLINE"
    )
    speed = cubic["max_angular_speed"]

    def flagged(limit: float) -> bool:
        out = run("validate", src, "--format", "json", "--max-angular-speed", str(limit))
        return any(
            f["code"] == "ANGULAR_SPEED" and f["node"] == cubic["target"]
            for f in json.loads(out.output)["files"][0]["findings"]
        )

    assert flagged(speed * 0.999)
    assert not flagged(speed * 1.001)


def test_validate_reads_csv_keys_as_written(tmp_path: Path):
    """The CSV reader no longer normalizes or sign-fixes quaternions (operations do), so
    validate sees the file's own keys."""
    path = tmp_path / "q.csv"
    path.write_text("time,qx,qy,qz,qw\n0,0,0,0,1.2\n1,0,0,0.1,-0.99\n")
    findings = json.loads(run("validate", path, "--format", "json").output)["files"][0]["findings"]
    codes = {f["code"]: f for f in findings}
    assert codes["QUAT_NON_UNIT"]["line"] == 2
    assert codes["SIGN_FLIP"]["line"] == 3
    # ... while every other command still gets unit, sign-continuous keys.
    out = tmp_path / "q.glb"
    assert run("convert", path, "-o", out).exit_code == 0
    (track,) = read_clips(load_gltf(out))[0].tracks
    np.testing.assert_allclose(np.linalg.norm(track.values, axis=1), 1.0, atol=1e-7)
    assert float(np.dot(track.values[0], track.values[1])) > 0


def test_validate_uses_matrix_tolerance(tmp_path: Path):
    path = tmp_path / "m.csv"
    path.write_text("time,m00,m01,m02,m10,m11,m12,m20,m21,m22\n0,1.05,0,0,0,1,0,0,0,1\n")
    assert run("validate", path).exit_code == 2  # not a rotation within 1e-2
    relaxed = run("validate", path, "--matrix-tolerance", "0.5")
    assert relaxed.exit_code == 0, relaxed.output


# -- options enforce their own rules ------------------------------------------------------
@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: ResampleOptions(tolerance_deg=0.1, fps=30), "--tolerance and --fps are excl"),
        (lambda: ResampleOptions(max_keys=3, fps=30), "--max-keys and --fps are exclusive"),
        (lambda: ResampleOptions(optimal=True, fps=30), "--optimal places adaptive keys"),
        (lambda: ResampleOptions(tolerance_deg=-1.0), "--tolerance -1.0: expected > 0"),
        (lambda: ResampleOptions(max_step_deg=180.0), "--max-step 180.0: expected >= 1 and <="),
        (lambda: ResampleOptions(method="cubic"), "--method 'cubic': expected one of slerp, squad"),
        (lambda: ResampleOptions(max_keys=0), "--max-keys 0: expected >= 1"),
        (lambda: ResampleOptions.if_requested(optimal=True), "--optimal applies when keys are"),
        (lambda: ResampleOptions.if_requested(max_step_deg=90.0), "--max-step applies when keys"),
        (lambda: ResampleOptions.if_requested(player="nlerp"), "--player applies when keys"),
        (lambda: ResampleOptions.if_requested(method="squad"), "--method applies when keys"),
        (lambda: RetimeOptions(speed=2.0, duration=1.0), "--speed and --duration are exclusive"),
        (lambda: RetimeOptions(start=2.0, end=1.0), "--end must not be before --start"),
        (lambda: RetimeOptions(speed=0.0), "--speed 0.0: expected > 0"),
        (lambda: CsvOptions(order="qqq"), "--order 'qqq': unknown Euler order"),
    ],
)
def test_library_refuses_contradictions(make, message: str):
    with pytest.raises(OptionError) as info:
        make()
    assert str(info.value).startswith(message)
    assert info.value.exit_code == 2


def test_if_requested_means_no_resample_without_a_placement():
    """Without a placement nothing is resampled; the value tolerances given are kept for
    storing every key (--compress), and options left at their defaults change nothing."""
    from quatanim.options import EncodeTolerances

    assert ResampleOptions.if_requested(method="slerp", max_step_deg=179.98) == (
        None,
        EncodeTolerances(),
    )
    assert ResampleOptions.if_requested(translation_tolerance=0.01) == (
        None,
        EncodeTolerances(translation_tolerance=0.01),
    )
    assert ResampleOptions.if_requested(fps=24.0) == (ResampleOptions(fps=24.0), EncodeTolerances())


def test_cli_flags_are_the_declared_fields():
    from quatanim.options import specs

    for command in ("resample", "retime"):
        text = run(command, "--help").output
        for _, _, spec in specs(ResampleOptions):
            assert spec.flag in text, (command, spec.flag)
    text = run("retime", "--help").output
    for _, _, spec in specs(RetimeOptions):
        assert spec.flag in text


def test_bad_order_is_a_usage_error(tmp_path: Path):
    src = tmp_path / "k.csv"
    src.write_text("time,rx,ry,rz\n0,0,0,0\n")
    result = run("convert", src, "-o", tmp_path / "k.glb", "--order", "qqq")
    assert result.exit_code == 2
    assert "--order 'qqq': unknown Euler order" in result.output
    assert not (tmp_path / "k.glb").exists()


@given(
    st.integers(1, 40),
    st.lists(
        st.tuples(
            st.integers(0, 39),
            st.integers(0, 3),
            st.sampled_from([np.nan, np.inf, -np.inf, 0.0, 1e-13, 1e200, -1e308]),
        ),
        max_size=4,
    ),
    st.sampled_from([np.float64, np.float32]),
)
def test_key_checks_find_what_a_row_by_row_reading_finds(n, changes, dtype):
    """The one-pass fast path of the key checks (finite sum, smallest squared norm) never
    hides a key: the first non-finite and the first zero key are the ones numpy finds row
    by row, for float64 and float32 keys, huge finite values included."""
    from quatanim import checks

    keys = np.tile(np.array([0.0, 0.0, 0.6, 0.8]), (n, 1))
    for row, col, value in changes:
        if row < n:
            keys[row, col] = value
            if value in (0.0, 1e-13):
                keys[row] = value  # a whole row that small: a zero quaternion
    with np.errstate(all="ignore"):
        keys = keys.astype(dtype)  # (1e200 is infinite in float32)
        bad = np.flatnonzero(~np.isfinite(keys).all(axis=1))
        zero = np.flatnonzero(np.sqrt((keys.astype(np.float64) ** 2).sum(axis=1)) < 1e-12)
    finite = checks.value_finiteness_problem(keys)
    assert (finite.key if finite else None) == (int(bad[0]) if bad.size else None)
    found = checks.zero_quat_problem(keys)
    assert (found.key if found else None) == (int(zero[0]) if zero.size else None)
    # the one-pass check of both rules: the finiteness problem first, else the zero one
    either = checks.rotation_key_problem(keys)
    expected = ("VALUE_NOT_FINITE", int(bad[0])) if bad.size else None
    if expected is None and zero.size:
        expected = ("QUAT_ZERO", int(zero[0]))
    assert ((either.code, either.key) if either else None) == expected
