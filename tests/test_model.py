import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from lidar2xodr.model import Transform, matrix_to_quat, quat_to_matrix


def _quat(yaw: float, pitch: float, roll: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()


angles = st.floats(-3.0, 3.0)


@given(angles, angles, angles)
def test_quaternion_matrix_round_trip(yaw: float, pitch: float, roll: float) -> None:
    q = _quat(yaw, pitch, roll)
    back = matrix_to_quat(quat_to_matrix(q))
    assert np.allclose(np.abs(back @ q), 1.0)


def test_transform_compose_and_inverse() -> None:
    a = Transform("map", "base_link", np.array([10.0, -2.0, 1.0]), _quat(0.3, 0.01, -0.02))
    b = Transform("base_link", "lidar", np.array([1.5, 0.0, 1.6]), _quat(0.0, 0.2, 0.0))
    p = np.array([[4.0, 1.0, -1.5], [20.0, -3.0, -1.6]])
    chained = (a @ b).apply(p)
    assert np.allclose(chained, a.apply(b.apply(p)))
    assert np.allclose((a @ b).inverse().apply(chained), p)
    assert (a @ b).parent == "map" and (a @ b).child == "lidar"


def test_successor_runs_start_at_heads_then_close_cycles() -> None:
    from lidar2xodr.model import successor_runs

    # 3 -> 0 -> 2 is a chain with head 3, 1 stands alone, 4 -> 5 -> 4 is a cycle
    runs = successor_runs(6, {3: 0, 0: 2, 4: 5, 5: 4})
    assert runs == [[1], [3, 0, 2], [4, 5]]
    assert successor_runs(0, {}) == []
