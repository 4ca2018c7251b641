"""service.warmup: the demo frame, and the kernels compiled (or loaded) before the first frame."""

from __future__ import annotations

import ast
from pathlib import Path

from api.schemas.frames import EXAMPLE_FRAME, EXAMPLE_OBJECTS
from service.centres import _carry_centres_kernel, centre_blend_kernel
from service.gesture.visibility import _id_buffer
from service.hand.builtin import default_hand
from service.hand.fit import _fold_kernel, _report_kernel
from service.hand.retarget import _carry_kernel
from service.objects import from_primitive
from service.pipeline import PlacedObject, parse_object_pose, validate_frame
from service.warmup import DEMO_OBJECT_ID, DEMO_SPHERE, demo_frame, warm_up

ROOT = Path(__file__).resolve().parents[2]


def test_warm_up_compiles_the_frame_kernels():
    seconds = warm_up()
    assert seconds > 0.0
    assert _id_buffer.signatures  # compiled for the engine's argument types
    assert centre_blend_kernel.signatures  # cor skinning
    assert _carry_centres_kernel.signatures  # a fitted hand's centres
    for fit_kernel in (_fold_kernel, _report_kernel, _carry_kernel):  # a tracked hand's fit
        assert fit_kernel.signatures
    assert warm_up() < 1.0  # the second time nothing is left to compile


def test_warm_up_needs_nothing_outside_the_installed_packages(monkeypatch, tmp_path):
    """An installed wheel (the container image) has no examples/ folder."""
    import service.hand.kinematics as kinematics

    monkeypatch.setattr(kinematics, "PRESETS_DIR", tmp_path)
    assert warm_up() > 0.0


def test_the_demo_frame_is_a_valid_grasp_and_the_apis_example():
    frame = demo_frame()
    assert frame == demo_frame() and frame is not demo_frame()  # a fresh copy each time
    sphere = from_primitive(DEMO_SPHERE, object_id=DEMO_OBJECT_ID)
    placed = [PlacedObject(sphere, parse_object_pose(o["pose"], "o")) for o in frame["objects"]]
    result = validate_frame(default_hand("right"), frame["hand"], placed)
    assert result.valid and result.gesture.label == "grasp"
    # the documentation's example frame is this one
    assert EXAMPLE_FRAME == {k: frame[k] for k in ("timestamp_ms", "hand")}
    assert EXAMPLE_OBJECTS == frame["objects"]


def test_the_kernel_decorator_is_a_leaf():
    """service/jit.py imports no module of cgahand (every kernel module imports it)."""
    tree = ast.parse((ROOT / "service" / "jit.py").read_text())
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert imported == {"__future__", "numba"}


def test_warm_up_compiles_the_quaternion_joint_kernel():
    """Tracked joint poses (position + orientation) go through their own kernel."""
    from service.hand.pose import _plain_pose_matrices

    warm_up()
    assert _plain_pose_matrices.signatures
