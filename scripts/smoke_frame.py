"""Print the request body of one frame for scripts/docker-smoke.sh: the README's grasp
example (built-in right hand, the demo sphere), with no dependency beyond Python."""

import json
from pathlib import Path

frame = json.loads((Path(__file__).resolve().parents[1] / "examples/frames/grasp.json").read_text())
print(json.dumps(frame))
