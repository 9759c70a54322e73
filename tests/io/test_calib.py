"""Calibration YAML (io/calib.py): parsing and every validation message."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from lidar2xodr.errors import InputError
from lidar2xodr.io.calib import read_calib, rpy_deg_to_quat


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "calib.yaml"
    path.write_text(text)
    return path


def test_quaternion(tmp_path: Path) -> None:
    path = _write(
        tmp_path,
        "parent: base_link\nchild: livox_frame\ntranslation: [1.2, 0, 1.85]\n"
        "rotation: [0, 0, 0.7071067811865476, 0.7071067811865476]\n",
    )
    tf = read_calib(path)
    assert (tf.parent, tf.child) == ("base_link", "livox_frame")
    np.testing.assert_allclose(tf.translation_m, [1.2, 0, 1.85])
    np.testing.assert_allclose(tf.apply(np.array([[1.0, 0, 0]])), [[1.2, 1.0, 1.85]], atol=1e-12)


def test_rpy(tmp_path: Path) -> None:
    path = _write(tmp_path, "parent: a\nchild: b\ntranslation: [0, 0, 0]\nrpy_deg: [10, -5, 30]\n")
    expected = Rotation.from_euler("xyz", [10, -5, 30], degrees=True).as_quat()
    np.testing.assert_allclose(read_calib(path).rotation_xyzw, expected, atol=1e-12)


@given(st.tuples(*(st.floats(-179, 179),) * 3))
def test_rpy_matches_scipy(rpy: tuple[float, float, float]) -> None:
    got = Rotation.from_quat(rpy_deg_to_quat(np.array(rpy))).as_matrix()
    want = Rotation.from_euler("xyz", rpy, degrees=True).as_matrix()
    np.testing.assert_allclose(got, want, atol=1e-9)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "parent: a\nchild: b\ntranslation: [0, 0]\nrpy_deg: [0, 0, 0]\n",
            "'translation' must be a list of 3",
        ),
        ("parent: a\nchild: b\ntranslation: [0, 0, 0]\n", "exactly one of 'rotation'"),
        (
            "parent: a\nchild: b\ntranslation: [0, 0, 0]\n"
            "rotation: [0, 0, 0, 1]\nrpy_deg: [0, 0, 0]\n",
            "exactly one of 'rotation'",
        ),
        (
            "parent: a\nchild: b\ntranslation: [0, 0, 0]\nrotation: [0, 0, 0, 2]\n",
            "unit length, has 2.000000",
        ),
        (
            "parent: a\nchild: b\ntranslation: [0, 0, .nan]\nrotation: [0, 0, 0, 1]\n",
            "finite numbers",
        ),
        ("parent: a\nchild: b\ntranslation: [0, 0, x]\nrotation: [0, 0, 0, 1]\n", "finite numbers"),
        (
            "child: b\ntranslation: [0, 0, 0]\nrotation: [0, 0, 0, 1]\n",
            "'parent' must be a frame name, got None",
        ),
        (
            "parent: a\nchild: b\ntranslation: [0, 0, 0]\nrotation: [0, 0, 0, 1]\nyaw: 3\n",
            "unknown key 'yaw'",
        ),
        ("- 1\n- 2\n", "must be a mapping"),
        ("parent: [unclosed\n", "not valid YAML"),
    ],
)
def test_invalid(tmp_path: Path, text: str, message: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(InputError, match=rf"calib\.yaml: .*{re.escape(message)}"):
        read_calib(path)


def test_collects_every_problem(tmp_path: Path) -> None:
    path = _write(tmp_path, "parent: a\ntranslation: 3\n")
    with pytest.raises(
        InputError, match=r"'child' must be.*; 'translation' must be.*; give exactly one"
    ):
        read_calib(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"nope\.yaml: cannot read calibration file"):
        read_calib(tmp_path / "nope.yaml")
