"""``cgahand demo``, ``cgahand figure`` and ``cgahand export``: the engine from a shell."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_parsers"]


def _demo(args: argparse.Namespace) -> int:
    from service.scenarios import demo_rows

    rows = demo_rows()
    head = ("scenario", "figure", "expected", "verdict", "gesture", "failing rules")
    table = [
        (
            r["scenario"],
            r["figure"],
            r["expected"],
            r["verdict"],
            r["gesture"],
            ", ".join(r["failing"]) or "-",
        )
        for r in rows
    ]
    widths = [max(len(str(x)) for x in col) for col in zip(head, *table, strict=True)]
    for line in (head, *table):
        print("  ".join(str(x).ljust(w) for x, w in zip(line, widths, strict=True)).rstrip())
    if args.reasons:
        for r in rows:
            for reason in r["reasons"]:
                print(f"{r['scenario']}: {reason}")
    matched = sum(r["matches_paper"] for r in rows)
    print(f"\n{matched} of {len(rows)} scenarios give the paper's verdict")
    return 0 if matched == len(rows) else 1


def _figure(args: argparse.Namespace) -> int:
    if args.kind == "skinning":
        from service.figures.skinning import render_skinning

        angles = tuple(float(a) for a in args.angles.split(","))
        out = render_skinning(args.out, subject=args.subject, angles=angles)
    else:
        from service.figures.scene import render_scene
        from service.hand.builtin import default_hand
        from service.scenarios import load_scenario, run_scenario

        if not args.id:
            print("cgahand figure scenario: give a scenario id, e.g. 8b", file=sys.stderr)
            return 2
        s = load_scenario(args.id)
        model = default_hand(s.hand.get("handedness", "right"))
        out = render_scene(
            args.out, model, s.hand, s.objects, run_scenario(s), s.skinning,
            title=f"{s.figure}: {s.title}",
        )  # fmt: skip
    print(out)
    return 0


def _export(args: argparse.Namespace) -> int:
    from service.export import mesh_bytes
    from service.hand.builtin import default_hand
    from service.hand.kinematics import angles_to_poses, load_preset
    from service.skinning import joint_motions, skin

    model = default_hand(args.hand)
    poses = angles_to_poses(model, load_preset(args.pose)["angles"])
    verts = skin(model, joint_motions(model, poses), args.skinning)
    out = Path(args.out)
    out.write_bytes(mesh_bytes(verts, model.faces, out.suffix or ".ply"))
    print(out)
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    demo = sub.add_parser("demo", help="the paper's experiments (Figs. 8–10) and their verdicts")
    demo.add_argument("--reasons", action="store_true", help="also print why each is invalid")
    demo.set_defaults(func=_demo)

    fig = sub.add_parser("figure", help="render a figure to PNG")
    fig.add_argument("kind", choices=["skinning", "scenario"])
    fig.add_argument("id", nargs="?", help="scenario id for `scenario` (8a … 10b)")
    fig.add_argument("--out", required=True, help="PNG path")
    fig.add_argument("--subject", choices=["finger", "hand"], default="finger",
                     help="skinning: a finger-like tube or the built-in hand")  # fmt: skip
    fig.add_argument("--angles", default="90,120", help="skinning: bend angles, degrees")
    fig.set_defaults(func=_figure)

    exp = sub.add_parser("export", help="a skinned built-in hand as PLY/GLB/OBJ/STL")
    exp.add_argument("--pose", default="grasp", help="a preset of examples/poses")
    exp.add_argument("--hand", choices=["left", "right"], default="right")
    exp.add_argument("--skinning", choices=["cor", "cga", "dqs", "lbs", "rigid"], default="cor")
    exp.add_argument("--out", required=True, help="file; the suffix picks the format")
    exp.set_defaults(func=_export)
