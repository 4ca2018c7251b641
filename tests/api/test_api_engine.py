"""Sessions whose engines live in worker processes (CGAHAND_ENGINE_WORKERS > 0) answer
exactly as sessions in the API process."""

from __future__ import annotations

import gc
import json
import os
import pickle
import signal
import sys
from pathlib import Path

import numpy as np
import pytest
from api_support import TestClient, assert_problem, eventually, make_settings
from frames_support import (
    GRASP_ANGLES,
    SPHERE,
    angles_frame,
    grasp_release_frames,
    new_session,
    without_timing,
)
from numba.core.registry import CPUDispatcher
from starlette.websockets import WebSocketDisconnect

import cga
from api.engine.messages import AddModel, CreateSession, DropModel, DropSession, RunFrame
from api.engine.worker import EngineHandler
from api.main import create_app
from service.hand import JOINT_NAMES, default_hand
from service.hand.kinematics import angles_to_poses
from service.objects import from_primitive
from service.objects import model as model_module
from service.prepared import PreparedHand, prepare_hand
from service.thresholds import Thresholds
from service.warmup import warm_up

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def clients(tmp_path_factory) -> tuple[TestClient, TestClient]:
    """The same data directory served in-process and with two engine workers."""
    data = Path(tmp_path_factory.mktemp("pool"))
    local = TestClient(create_app(make_settings(data / "local")))
    pooled = TestClient(create_app(make_settings(data / "pooled", engine_workers=2)))
    with local, pooled:
        yield local, pooled


def _pool(client):
    return client.app.state.engines


def test_sessions_in_workers_give_the_same_results_and_summary(clients):
    local, pooled = clients
    assert len(local.app.state.engines) == 0 and len(_pool(pooled)) == 2
    frames = grasp_release_frames()
    sids = {c: new_session(c) for c in clients}
    results = {}
    for c, sid in sids.items():
        results[c] = [c.post(f"/v1/sessions/{sid}/frames", json=f).json() for f in frames]
    plain = {c: [without_timing(r) for r in rs] for c, rs in results.items()}
    assert plain[local] == plain[pooled]
    assert {r["hand_state"] for r in results[pooled]} >= {"free", "manipulating"}
    detail = {c: c.get(f"/v1/sessions/{sid}").json() for c, sid in sids.items()}
    assert detail[pooled]["frames"] == len(frames)
    assert detail[local]["summary"]["events"] == detail[pooled]["summary"]["events"]
    for c, sid in sids.items():
        assert c.delete(f"/v1/sessions/{sid}").status_code == 204


def test_a_stream_to_a_worker_session(clients):
    local, pooled = clients
    frames = grasp_release_frames(steps=4, hold=2)
    answers = {}
    for c in clients:
        sid = new_session(c)
        with c.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
            answers[c] = []
            for f in frames:
                ws.send_text(json.dumps(f))
                answers[c].append(json.loads(ws.receive_text()))
        c.delete(f"/v1/sessions/{sid}")
    assert all(a["type"] == "result" for a in answers[pooled])
    plain = {c: [without_timing(a) for a in answers[c]] for c in clients}
    assert plain[local] == plain[pooled]


def test_sessions_spread_over_the_workers_and_free_them(clients):
    _, pooled = clients
    pool = _pool(pooled)
    assert [w.load for w in pool.workers] == [0, 0]
    sids = [new_session(pooled) for _ in range(5)]
    assert sorted(w.load for w in pool.workers) == [2, 3]
    for sid in sids:
        pooled.delete(f"/v1/sessions/{sid}")
    assert [w.load for w in pool.workers] == [0, 0]
    # the workers keep the models for their next sessions: nothing is sent again
    held = [set(w.models) for w in pool.workers]
    assert all(held)
    pooled.delete(f"/v1/sessions/{new_session(pooled)}")
    assert [set(w.models) for w in pool.workers] == held


def test_a_deleted_object_leaves_the_workers(clients):
    """An object the API frees (deleted, its sessions gone) is dropped by the workers
    that held it."""
    _, pooled = clients
    pool = _pool(pooled)
    body = {"name": "box", "primitive": {"type": "box", "extents": [0.04] * 3}}
    created = pooled.post("/v1/objects", json=body)
    assert created.status_code == 201, created.text
    box = created.json()["id"]
    before = [set(w.models) for w in pool.workers]
    sid = new_session(pooled, [{"object_id": box, "pose": SPHERE[0]["pose"]}])
    worker = pooled.app.state.sessions.get(sid).engine.worker
    assert eventually(lambda: len(worker.models) > len(before[pool.workers.index(worker)]))
    pooled.delete(f"/v1/sessions/{sid}")
    assert pooled.delete(f"/v1/objects/{box}").status_code == 204
    gc.collect()
    assert eventually(lambda: [set(w.models) for w in pool.workers] == before)


def test_engine_errors_come_back_as_problems(clients):
    _, pooled = clients
    sid = new_session(pooled)
    assert pooled.post(f"/v1/sessions/{sid}/frames", json=angles_frame(0.2, 100.0)).is_success
    r = pooled.post(f"/v1/sessions/{sid}/frames", json=angles_frame(0.2, 50.0))
    assert_problem(r, 422, contains="back in time")
    foreign = {**angles_frame(0.2, 200.0), "objects": [{"object_id": "demo-cuboid"}]}
    assert_problem(pooled.post(f"/v1/sessions/{sid}/frames", json=foreign), 422)
    with pooled.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.send_text(json.dumps(angles_frame(0.2, 10.0)))
        answer = json.loads(ws.receive_text())
        assert (answer["type"], answer["status"]) == ("error", 422)
    assert pooled.get(f"/v1/sessions/{sid}").json()["frames"] == 1  # nothing lost
    pooled.delete(f"/v1/sessions/{sid}")


def test_a_stopped_worker_loses_its_sessions_and_is_started_again(clients):
    _, pooled = clients
    pool = _pool(pooled)
    sid = new_session(pooled)
    worker = pooled.app.state.sessions.get(sid).engine.worker
    os.kill(worker.process.pid, signal.SIGKILL)
    worker.process.join(timeout=10)
    r = pooled.post(f"/v1/sessions/{sid}/frames", json=angles_frame(0.3))
    assert_problem(r, 404, contains="engine worker stopped")
    with pooled.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_text()
    assert closed.value.code == 4404 and "engine worker stopped" in closed.value.reason
    assert pooled.delete(f"/v1/sessions/{sid}").status_code == 204
    fresh = new_session(pooled)  # the stopped worker is replaced
    assert eventually(lambda: pool.ready_count() == 2, 60)
    assert pooled.post(f"/v1/sessions/{fresh}/frames", json=angles_frame(0.3)).is_success
    pooled.delete(f"/v1/sessions/{fresh}")


def test_worker_count_setting(settings_factory):
    assert settings_factory(engine_workers=3).engine_worker_count == 3
    assert settings_factory(engine_workers=0).engine_worker_count == 0
    auto = settings_factory(engine_workers=None).engine_worker_count
    cores = len(os.sched_getaffinity(0))
    assert auto == (cores if cores > 1 else 0)


def test_a_worker_prepares_an_object_when_it_receives_it(monkeypatch):
    """The worker's request handler (what ``engine_main`` serves) on the pickles the pool
    sends: the object is ready when it arrives; creating the session and its frames
    build nothing."""
    sphere = from_primitive({"type": "sphere", "radius": 0.03}, object_id="demo-sphere")
    hand = prepare_hand(default_hand("right"))
    built = []
    real = model_module.prepare_collision

    def counted(*args, **kwargs):
        built.append(args[0].shape)
        return real(*args, **kwargs)

    monkeypatch.setattr(model_module, "prepare_collision", counted)
    handler = EngineHandler()
    for key, model in (("h", hand), ("o", sphere)):
        blob = pickle.dumps(model, protocol=pickle.HIGHEST_PROTOCOL)
        handler(AddModel(key, blob))
    assert len(built) == 1 and not handler.models["o"].collision.mesh.nodes.flags.writeable
    pose = np.eye(4)
    pose[:3, 3] = SPHERE[0]["pose"]["position"]
    handler(CreateSession("s", "h", (("o", pose),), "cga", Thresholds()))
    for i in range(3):
        frame = angles_frame(1.0 - 0.02 * i, timestamp_ms=11.0 * i)
        reply = handler(RunFrame("s", frame))
    assert json.loads(reply.json.result)["contacts"] and reply.frames == 3
    assert len(built) == 1


def test_a_worker_keeps_unused_models_within_its_budget_and_drops_freed_ones():
    """Models no session uses stay for the next session, the least recently used
    dropped beyond the budget; one the API freed goes once no session uses it."""
    blobs = {"h": pickle.dumps(prepare_hand(default_hand("right")))}
    for i in range(3):
        sphere = from_primitive({"type": "sphere", "radius": 0.03}, object_id=f"s{i}")
        blobs[f"o{i}"] = pickle.dumps(sphere)
    handler = EngineHandler(keep_unused_bytes=sum(len(blobs[k]) for k in ("h", "o0", "o1")))

    def session(sid: str, *objects: str) -> None:
        for key in ("h", *objects):
            if key not in handler.models:
                handler(AddModel(key, blobs[key]))
        placed = tuple((key, np.eye(4)) for key in objects)
        handler(CreateSession(sid, "h", placed, "cga", Thresholds()))

    session("a", "o0")
    assert handler(DropSession("a")) == []  # within the budget: kept
    session("b", "o1")
    assert handler(DropSession("b")) == []
    assert set(handler.models) == {"h", "o0", "o1"}
    session("c", "o2")
    assert handler(DropSession("c")) == ["o0"]  # over the budget: the oldest unused
    assert handler(DropModel("o1")) == ["o1"]  # freed and unused: at once
    session("d")
    assert handler(DropModel("h")) == []  # freed, but session d uses it
    assert "h" in handler.models
    assert handler(DropSession("d")) == ["h"]
    assert set(handler.models) == {"o2"}
    assert handler(DropSession("d")) == [] and handler(DropModel("h")) == []  # gone already


def _kernel_signatures() -> int:
    """Compiled versions of every numba kernel of the engine loaded so far."""
    kernels = {
        value
        for name, module in list(sys.modules.items())
        if name.startswith("service.") and module is not None
        for value in vars(module).values()
        if isinstance(value, CPUDispatcher)
    }
    return sum(len(k.signatures) for k in kernels)


def test_a_worker_prepares_a_hand_when_it_receives_it():
    """A hand arrives prepared (its skinning, collision and gesture tables, as the
    catalog holds it), its model's arrays read-only again: the session uses that
    prepared hand, and its first frames (angles, and tracked joint poses: the
    quaternion kernel) compile no new kernel version."""
    warm_up()
    hand = default_hand("right")
    poses = angles_to_poses(hand, GRASP_ANGLES)
    quaternions = cga.matrix_to_quaternion(poses[:, :3, :3])
    joints = {
        name: {"position": p[:3, 3].tolist(), "orientation": q.tolist()}
        for name, p, q in zip(JOINT_NAMES, poses, quaternions, strict=True)
    }
    handler = EngineHandler()
    blob = pickle.dumps(prepare_hand(hand), protocol=pickle.HIGHEST_PROTOCOL)
    handler(AddModel("h", blob))
    received = handler.models["h"]
    assert isinstance(received, PreparedHand) and received.model is not hand
    model = received.model
    assert not any(getattr(model, f).flags.writeable
                   for f in ("vertices", "bind", "weights", "faces"))  # fmt: skip
    before = _kernel_signatures()
    handler(CreateSession("s", "h", (), "cga", Thresholds()))
    assert handler.sessions["s"].engine.prepared is received
    frames = [
        angles_frame(0.5, 0.0),
        {"timestamp_ms": 11.0, "hand": {"handedness": "right", "joints": joints}},
    ]
    for frame in frames:
        handler(RunFrame("s", frame))
    assert _kernel_signatures() == before
