"""Execution details never change values: the two-half split, threads, scratch reuse."""

from __future__ import annotations

import numpy as np
import pytest

from lesioncurv.curvature import curvatures, face_curvatures, geometry, mesh_geometry
from phantoms import meshes


@pytest.fixture
def split_everything(monkeypatch: pytest.MonkeyPatch) -> None:
    """Split every mesh in two halves, as meshes of >= SPLIT_MIN_FACES faces are."""
    monkeypatch.setattr(geometry, "SPLIT_MIN_FACES", 0)


@pytest.fixture
def restore_threads() -> object:
    before = geometry.get_num_threads()
    yield
    geometry.set_num_threads(before)


def _torus() -> tuple[np.ndarray, np.ndarray]:
    return meshes.torus(60, 30, jitter=0.2, seed=3)


def _assert_same_bits(first: dict[str, np.ndarray], second: dict[str, np.ndarray]) -> None:
    assert first.keys() == second.keys()
    for key in first:
        assert np.array_equal(first[key], second[key], equal_nan=True), key


def test_split_matches_whole_mesh_to_rounding(monkeypatch: pytest.MonkeyPatch) -> None:
    v, f = _torus()
    whole = curvatures(v, f)
    monkeypatch.setattr(geometry, "SPLIT_MIN_FACES", 0)
    halves = curvatures(v, f)
    assert whole.keys() == halves.keys()
    for key in whole:
        scale = np.abs(whole[key]).max()
        # the halves' sums are added per vertex: reassociation only (the angle deficit
        # G_vertex cancels two sums of ~2π, so its rounding is relatively larger)
        np.testing.assert_allclose(halves[key], whole[key], rtol=0, atol=1e-10 * scale)


@pytest.mark.usefixtures("split_everything", "restore_threads")
def test_threads_give_identical_bits() -> None:
    v, f = _torus()
    geometry.set_num_threads(1)
    one = curvatures(v, f)
    one_faces = face_curvatures(v, f)
    geometry.set_num_threads(2)
    two = curvatures(v, f)
    two_faces = face_curvatures(v, f)
    _assert_same_bits(one, two)
    _assert_same_bits(one_faces, two_faces)


@pytest.mark.usefixtures("split_everything")
def test_scratch_reuse_does_not_leak_between_calls() -> None:
    big_v, big_f = _torus()
    small_v, small_f = meshes.icosphere(2, radius=3.0)
    geometry.clear_workspaces()
    fresh_small = curvatures(small_v, small_f)
    fresh_big = curvatures(big_v, big_f)
    # the big call grew the scratch; the small one reuses it, then the big one again
    again_small = curvatures(small_v, small_f)
    again_big = curvatures(big_v, big_f)
    _assert_same_bits(fresh_small, again_small)
    _assert_same_bits(fresh_big, again_big)
    # results are fresh arrays, never views of the scratch
    again_small["H_triangular"][:] = 7.0
    assert not np.array_equal(
        curvatures(small_v, small_f)["H_triangular"], again_small["H_triangular"]
    )


def test_geometry_fields_computed_on_demand_match_the_sums() -> None:
    v, f = _torus()
    g = mesh_geometry(v, f)
    np.testing.assert_allclose(
        geometry.scatter_to_vertices(f, g.tip_angles, len(v)), g.tip_angle_sums, rtol=1e-13
    )
    np.testing.assert_allclose(g.cotangents * g.double_face_areas[:, None], g.corner_dots)


def test_set_num_threads_rejects_nonsense() -> None:
    with pytest.raises(ValueError, match="positive integer"):
        geometry.set_num_threads(0)
    with pytest.raises(ValueError, match="positive integer"):
        geometry.set_num_threads(True)


def test_threads_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(geometry, "_threads", None)
    monkeypatch.setenv("LESIONCURV_THREADS", "1")
    assert geometry.get_num_threads() == 1
    monkeypatch.setattr(geometry, "_threads", None)
    monkeypatch.setenv("LESIONCURV_THREADS", "two")
    with pytest.warns(RuntimeWarning, match="not an integer"):
        assert geometry.get_num_threads() == 1
    monkeypatch.setattr(geometry, "_threads", None)


@pytest.mark.usefixtures("restore_threads")
def test_a_failing_half_waits_for_the_other() -> None:
    geometry.set_num_threads(2)
    finished = []

    def task(index: int, lo: int, hi: int) -> None:
        if index == 0:
            raise RuntimeError("first half fails")
        import time

        time.sleep(0.2)
        finished.append(index)

    with pytest.raises(RuntimeError, match="first half"):
        geometry.run_split(task, [(0, 1), (1, 2)])
    assert finished == [1]  # the second half was done before the error propagated
