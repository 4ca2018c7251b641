"""``POST /v1/replay`` (JSON, JSON array, JSONL, multipart) and ``cgahand replay`` locally."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from api_support import assert_problem
from frames_support import SPHERE, angles_frame, assert_same_results, grasp_release_frames, jsonl

from api.cli import main
from api.replay_cli import format_summary, parse_object_spec
from api.schemas.sessions import ReplayRequest

NDJSON = {"content-type": "application/x-ndjson"}
HEADER = {"model": "builtin-right", "objects": SPHERE}


@pytest.fixture(scope="module")
def frames() -> list[dict]:
    return grasp_release_frames()


def check_summary(body: dict, n: int) -> None:
    summary = body["summary"]
    assert summary["frames"] == n
    assert [e["event"] for e in summary["events"]] == ["grasp_start", "release"]
    assert summary["time_to_grasp_ms"] > 0 and summary["frames_valid"] > 0
    assert summary["contacts_per_segment"]


def test_json_body_matches_a_session(client, frames):
    r = client.post("/v1/replay", json={**HEADER, "frames": frames})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["model"] == "builtin-right" and body["skinning"] == "cor"
    assert len(body["frames"]) == len(frames)
    check_summary(body, len(frames))
    sid = client.post("/v1/sessions", json=HEADER).json()["session_id"]
    for frame, replayed in zip(frames, body["frames"], strict=True):
        live = client.post(f"/v1/sessions/{sid}/frames", json=frame).json()
        assert_same_results(live, replayed, atol=0.0)


def test_openapi_example_is_accepted(client):
    example = ReplayRequest.model_config["json_schema_extra"]["examples"][0]
    assert client.post("/v1/replay", json=example).status_code == 200


def test_summary_only(client, frames):
    r = client.post(
        "/v1/replay", params={"include_frames": "false"}, json={**HEADER, "frames": frames}
    )
    assert r.status_code == 200 and r.json()["frames"] is None
    check_summary(r.json(), len(frames))


def test_a_bare_array_of_frames(client):
    r = client.post("/v1/replay", json=[angles_frame(0.0), angles_frame(0.5)])
    assert r.status_code == 200, r.text
    assert r.json()["summary"]["frames"] == 2


def test_jsonl_body_with_a_header_line(client, frames):
    r = client.post("/v1/replay", content=jsonl(frames, HEADER), headers=NDJSON)
    assert r.status_code == 200, r.text
    check_summary(r.json(), len(frames))
    no_header = client.post("/v1/replay", content=jsonl(frames[:3]), headers=NDJSON)
    assert no_header.status_code == 200 and no_header.json()["summary"]["frames"] == 3


def test_multipart_file_with_form_fields_overriding_the_header(client, frames):
    header = {**HEADER, "skinning": "lbs"}
    r = client.post(
        "/v1/replay",
        files={"file": ("take.jsonl", jsonl(frames, header), "application/x-ndjson")},
        data={"skinning": "dqs", "thresholds": json.dumps({"min_contacts": 2})},
    )
    assert r.status_code == 200, r.text
    assert r.json()["skinning"] == "dqs" and r.json()["thresholds"]["min_contacts"] == 2
    r = client.post(
        "/v1/replay",
        files={"file": ("take.jsonl", jsonl(frames[:2]), "application/x-ndjson")},
        data={"objects": json.dumps(SPHERE)},
    )
    assert r.status_code == 200, r.text
    assert r.json()["summary"]["objects"][0]["object_id"] == "demo-sphere"


def test_more_frames_than_the_limit_is_413(client_factory):
    client = client_factory(max_replay_frames=3)
    four = [angles_frame(0.1 * i) for i in range(4)]
    for r in (
        client.post("/v1/replay", json={"frames": four}),
        client.post("/v1/replay", json=four),
        client.post("/v1/replay", content=jsonl(four, HEADER), headers=NDJSON),
        client.post("/v1/replay", files={"file": ("t.jsonl", jsonl(four), "text/plain")}),
    ):
        assert_problem(r, 413, contains="CGAHAND_MAX_REPLAY_FRAMES")
    assert client.post("/v1/replay", json={"frames": four[:3]}).status_code == 200


def test_errors_name_the_line_or_frame(client):
    good, bad = json.dumps(angles_frame(0.1)), json.dumps({"hand": {"handedness": "right"}})
    r = client.post("/v1/replay", content=f"{good}\n\n{bad}\n".encode(), headers=NDJSON)
    body = assert_problem(r, 422)
    assert body["errors"][0]["loc"][:3] == ["body", "line", 3]
    assert_problem(client.post("/v1/replay", content=b"{oops\n", headers=NDJSON), 400)
    backwards = [angles_frame(0.1, 100.0), angles_frame(0.1, 50.0)]
    r = client.post("/v1/replay", content=jsonl(backwards), headers=NDJSON)
    assert_problem(r, 422, contains="frame 1 (line 2)")
    r = client.post("/v1/replay", json={"frames": backwards})
    assert_problem(r, 422, contains="frame 1")
    r = client.post("/v1/replay", json={"frames": []})
    assert_problem(r, 422)
    assert_problem(client.post("/v1/replay", content=jsonl([]), headers=NDJSON), 422)
    header = {"objects": [{"object_id": "ghost"}]}
    r = client.post("/v1/replay", content=jsonl([angles_frame(0)], header), headers=NDJSON)
    assert_problem(r, 404, contains="ghost")
    r = client.post("/v1/replay", content=jsonl([angles_frame(0)], {"colour": 1}), headers=NDJSON)
    assert_problem(r, 422)
    r = client.post(
        "/v1/replay",
        files={"file": ("t.jsonl", jsonl([angles_frame(0)]), "text/plain")},
        data={"thresholds": "{not json"},
    )
    assert_problem(r, 400)
    r = client.post("/v1/replay", content=b"\xff\xfe", headers=NDJSON)
    assert_problem(r, 400)


def test_unsupported_media_type_is_415(client):
    r = client.post("/v1/replay", content=b"<frames/>", headers={"content-type": "application/xml"})
    assert_problem(r, 415)


# -- the command line, engine in process -------------------------------------------------


def test_cli_replay_locally(tmp_path, frames, capsys, monkeypatch):
    monkeypatch.setenv("CGAHAND_DATA_DIR", str(tmp_path / "none"))
    path = tmp_path / "take.jsonl"
    path.write_bytes(jsonl(frames, {"skinning": "dqs"}))
    out_path = tmp_path / "results.jsonl"
    code = main(
        [
            "replay",
            str(path),
            "--object",
            "demo-sphere@-0.04,-0.08,-0.08",
            "--results",
            str(out_path),
        ]
    )
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "grasp_start" in captured.out and "release" in captured.out
    assert "frames valid" in captured.out and "thumb-DP" in captured.out
    assert f"{len(frames)}/{len(frames)} frames" in captured.err
    lines = out_path.read_text().splitlines()
    assert len(lines) == len(frames) and json.loads(lines[0])["frame"] == 0
    assert not (tmp_path / "none").exists()  # no store created where there was none


def test_cli_replay_json_summary_and_errors(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("CGAHAND_DATA_DIR", str(tmp_path / "none"))
    path = tmp_path / "take.jsonl"
    path.write_bytes(jsonl([angles_frame(0.0), angles_frame(0.5)]))
    assert (
        main(["replay", str(path), "--json", "--no-progress", "--threshold", "min_contacts=2"]) == 0
    )
    assert json.loads(capsys.readouterr().out)["frames"] == 2
    assert main(["replay", str(path), "--object", "ghost"]) == 1
    assert "ghost" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "missing.jsonl")]) == 1
    assert "cannot read" in capsys.readouterr().err
    path.write_bytes(jsonl([angles_frame(0.1, 100.0), angles_frame(0.1, 50.0)]))
    assert main(["replay", str(path), "--no-progress"]) == 1  # named as /v1/replay names it
    assert "frame 1 (line 2): " in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["replay", str(path), "--object", "x@1,2"])


def test_object_specs_and_the_table():
    assert parse_object_spec("a") == {"object_id": "a"}
    assert parse_object_spec("a@1,2,3")["pose"]["orientation"] == [0.0, 0.0, 0.0, 1.0]
    assert parse_object_spec("a@1,2,3,0,0,1,0")["pose"]["orientation"] == [0.0, 0.0, 1.0, 0.0]
    for bad in ("@1,2,3", "a@1,2", "a@x,y,z"):
        with pytest.raises(ValueError):
            parse_object_spec(bad)
    table = format_summary({"frames": 0, "frames_valid": 0, "events": []})
    assert "frames" in table


def test_cli_replays_the_shipped_sequence_with_its_inline_scene(tmp_path, capsys, monkeypatch):
    """examples/sequences/hold-rod.jsonl defines its rod inline (`scene`) and carries
    notes (`recording`): the local replay builds the rod and finds both events."""
    monkeypatch.setenv("CGAHAND_DATA_DIR", str(tmp_path / "none"))
    recording = Path(__file__).resolve().parents[2] / "examples" / "sequences" / "hold-rod.jsonl"
    assert main(["replay", str(recording), "--json", "--no-progress"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert [e["event"] for e in summary["events"]] == ["grasp_start", "release"]
    assert summary["frames"] == len(recording.read_text().splitlines()) - 1
