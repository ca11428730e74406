"""Property-based tests of the runtime API (hypothesis): whatever a caller passes, the
Stepper answers with a result or the project's own error, never a raw numpy exception;
a restored state is refused unless its canonical frame is a unit rotation about +Y."""
from __future__ import annotations

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from usdinbetween.interchange import quat  # noqa: E402
from usdinbetween.interchange.errors import UsdInbetweenError  # noqa: E402
from usdinbetween.runtime.stepper import BatchStepper, Stepper, default_model_path  # noqa: E402

if not default_model_path().is_file():  # pragma: no cover
    pytest.skip("no shipped model", allow_module_level=True)

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def handles(make_motion):
    s = Stepper()
    rot, root = make_motion(20, 3)
    h = s.start(rot[:10], root[:10], rot[-1], root[-1], 5)
    b = BatchStepper()
    hb = b.start([rot[:10]] * 3, [root[:10]] * 3, [rot[-1]] * 3, [root[-1]] * 3, [5, 6, 7])
    return s, h, b, hb


@SETTINGS
@given(angle=st.floats(-np.pi, np.pi), scale=st.one_of(st.floats(0.0, 0.98), st.floats(1.02, 1e6)))
def test_restore_refuses_a_non_unit_yaw(handles, angle, scale):
    s, h, _, _ = handles
    state = s.save(h)
    state["yaw"] = (quat.from_angle_axis(angle, np.array([0.0, 1.0, 0.0])) * scale)[None]
    with pytest.raises(UsdInbetweenError, match="yaw"):
        s.restore(state)


@SETTINGS
@given(angle=st.floats(-np.pi, np.pi))
def test_restore_of_a_unit_yaw_gives_unit_quaternions(handles, angle):
    s, h, _, _ = handles
    state = s.save(h)
    state["yaw"] = quat.from_angle_axis(angle, np.array([0.0, 1.0, 0.0]))[None]
    r = s.restore(state)
    pose = s.step(r)
    n = np.linalg.norm(pose.rot, axis=-1)
    assert np.allclose(n, 1.0, atol=1e-5) and np.isfinite(pose.root).all()


@SETTINGS
@given(axis=st.sampled_from([[1.0, 0, 0], [0, 0, 1.0], [1.0, 1.0, 0]]), angle=st.floats(0.05, 3.0))
def test_restore_refuses_a_tilted_yaw(handles, axis, angle):
    s, h, _, _ = handles
    state = s.save(h)
    state["yaw"] = quat.from_angle_axis(angle, np.array(axis) / np.linalg.norm(axis))[None]
    with pytest.raises(UsdInbetweenError):
        s.restore(state)


@SETTINGS
@given(index=st.integers(-50, 50))
def test_extract_outside_the_batch_raises(handles, index):
    _, _, b, hb = handles
    if -3 <= index < 3:
        assert b.extract(hb, index).batch == 1
    else:
        with pytest.raises(UsdInbetweenError, match="outside the batch"):
            b.extract(hb, index)


JUNK = st.one_of(st.none(), st.text(max_size=3), st.integers(-5, 5), st.floats(allow_nan=True),
                 st.lists(st.floats(allow_nan=True), max_size=5), st.just(np.zeros((2, 2))),
                 st.just(np.array(["a", "b"])), st.just(object()))


@SETTINGS
@given(key=st.sampled_from(["rot", "root", "h", "c", "yaw", "origin", "sign", "frames_left", "tta", "noise",
                            "contract_version", "hidden", "batched"]), value=JUNK)
def test_restore_of_junk_raises_the_projects_error(handles, key, value):
    s, h, _, _ = handles
    state = s.save(h)
    state[key] = value
    try:
        s.restore(state)
    except UsdInbetweenError:
        pass


@SETTINGS
@given(value=JUNK, what=st.sampled_from(["context_rot", "context_root", "target_rot", "target_root", "n_frames",
                                         "sigma"]))
def test_start_with_junk_raises_the_projects_error(handles, make_motion, value, what):
    s, _, _, _ = handles
    rot, root = make_motion(12, 1)
    args = dict(context_rot=rot[:10], context_root=root[:10], target_rot=rot[-1], target_root=root[-1], n_frames=4)
    args[what] = value
    try:
        s.start(**args)
    except UsdInbetweenError:
        pass


@pytest.mark.parametrize("where", ["context", "target"])
def test_positions_beyond_100_km_are_refused(handles, make_motion, where):
    """The graph runs in float32: a root 1e9 cm out is rounded to 64 cm steps and 1e30
    overflowed, answered without a word (found by QA); the command line's limit applies."""
    s = handles[0]
    rot, root = make_motion(20, 3)
    far = root.copy()
    far[:, 0] += 1e30
    ctx, tgt = (far, root) if where == "context" else (root, far)
    with pytest.raises(UsdInbetweenError, match="beyond"):
        s.start(rot[:10], ctx[:10], rot[-1], tgt[-1], 5)
    h = s.start(rot[:10], root[:10] + 5e6, rot[-1], root[-1] + 5e6, 5)      # 50 km out is still fine
    assert np.isfinite(s.step(h).root).all()


def test_set_target_index_and_key_velocity_arguments_are_named(handles, make_motion):
    """A row index outside the batch and key_velocity's arguments out of order got a
    generic shape message and a raw IndexError (found by QA)."""
    from usdinbetween.runtime.inbetween import key_velocity
    b, hb = handles[2], handles[3]
    rot, root = make_motion(20, 3)
    with pytest.raises(UsdInbetweenError, match="index 9 does not select rows of a batch of 3"):
        b.set_target(hb, rot[-1], root[-1], index=9)
    with pytest.raises(UsdInbetweenError, match="key_velocity"):
        key_velocity(rot[0], root[0], rot[1], root[1])
