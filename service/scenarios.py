"""The paper's experiments (Figs. 8–10) as data: a pose, objects and the expected verdict.

Each scenario is a JSON file in ``examples/scenarios/``::

    {"id": "8b", "figure": "Fig. 8(b)", "title": "...",
     "expected": {"valid": true, "gesture": "grasp", "failing": []},
     "hand": {"handedness": "right", "angles": {...}, "wrist": {"position", "orientation"}},
     "objects": [{"object_id": "cuboid", "name": "cuboid", "friction": 0.5,
                  "primitive": {...} | "mesh": {...}, "pose": {"position", "orientation"}}],
     "thresholds": {...}, "skinning": "cor"}

``run_scenario`` evaluates one through the stateless pipeline; ``demo_rows`` gives the
table ``cgahand demo`` prints. The placements were made by
``examples/scenarios/generate.py`` from the built-in hand's skinned fingertips.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from service.errors import InvalidInput, NotFound
from service.hand.builtin import default_hand
from service.objects import from_mesh, from_primitive
from service.pipeline import PlacedObject, parse_object_pose, validate_frame
from service.results import FrameResult
from service.skinning import DEFAULT_METHOD
from service.thresholds import Thresholds

__all__ = [
    "SCENARIOS_DIR",
    "Scenario",
    "demo_rows",
    "list_scenarios",
    "load_scenario",
    "run_scenario",
]

SCENARIOS_DIR = Path(__file__).resolve().parents[1] / "examples" / "scenarios"


@dataclass(frozen=True)
class Scenario:
    id: str
    figure: str
    title: str
    expected: dict
    hand: dict
    objects: list[PlacedObject]
    thresholds: Thresholds
    skinning: str


def list_scenarios() -> list[str]:
    """Ids of the shipped scenarios in the paper's order (8a, 8b, 9a, …, 10b)."""
    stems = [p.stem for p in SCENARIOS_DIR.glob("*.json")]
    return sorted(stems, key=lambda s: (int("".join(ch for ch in s if ch.isdigit()) or 0), s))


def place_object(spec: Mapping) -> PlacedObject:
    """A scenario object spec (id, primitive or mesh, friction, pose) built and placed."""
    oid = spec["object_id"]
    kwargs = {
        "name": spec.get("name", oid),
        "friction": spec.get("friction", 0.5),
        "object_id": oid,
    }
    if "primitive" in spec:
        model = from_primitive(spec["primitive"], **kwargs)
    elif "mesh" in spec:
        model = from_mesh(spec["mesh"]["vertices"], spec["mesh"]["faces"], **kwargs)
    else:
        raise InvalidInput(f"scenario object '{oid}' has neither `primitive` nor `mesh`")
    return PlacedObject(model, parse_object_pose(spec.get("pose"), f"object '{oid}'"))


def load_scenario(scenario_id: str) -> Scenario:
    """Read ``examples/scenarios/<id>.json``."""
    path = SCENARIOS_DIR / f"{scenario_id}.json"
    if not path.is_file():
        raise NotFound(f"no scenario '{scenario_id}'; expected one of {list_scenarios()}")
    data = json.loads(path.read_text())
    return Scenario(
        id=data["id"],
        figure=data.get("figure", ""),
        title=data.get("title", ""),
        expected=data["expected"],
        hand=data["hand"],
        objects=[place_object(o) for o in data["objects"]],
        thresholds=Thresholds.from_mapping(data.get("thresholds")),
        skinning=data.get("skinning", DEFAULT_METHOD),
    )


def run_scenario(scenario: Scenario) -> FrameResult:
    """The verdict of the stateless pipeline on the scenario's frame."""
    model = default_hand(scenario.hand.get("handedness", "right"))
    return validate_frame(
        model, scenario.hand, scenario.objects, scenario.skinning, scenario.thresholds
    )


_RULE_NAMES = ("gesture_recognized", "enough_contacts", "thumb_distal_contact", "friction_cone")


def failing_rules(result: FrameResult) -> list[str]:
    flags = result.rules.flags()
    return [name for name in _RULE_NAMES if not flags[name]]


def demo_rows() -> list[dict]:
    """One row per scenario: expected and obtained verdict, gesture and failing rules."""
    rows = []
    for sid in list_scenarios():
        s = load_scenario(sid)
        r = run_scenario(s)
        failing = failing_rules(r)
        ok = r.valid == s.expected["valid"] and set(failing) == set(s.expected.get("failing", []))
        if "gesture" in s.expected:
            ok = ok and r.gesture.label == s.expected["gesture"]
        rows.append(
            {
                "scenario": s.id,
                "figure": s.figure,
                "title": s.title,
                "expected": "valid" if s.expected["valid"] else "invalid",
                "verdict": "valid" if r.valid else "invalid",
                "gesture": r.gesture.label,
                "contacts": ", ".join(
                    f"{c.finger}-{c.segment}" if c.segment else c.finger for c in r.contacts
                ),
                "failing": failing,
                "reasons": list(r.rules.reasons),
                "matches_paper": ok,
            }
        )
    return rows
