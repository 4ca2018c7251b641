"""A picture of the viewer: ``GET /viewer`` of a running service in headless Chromium,
a recording replayed and one of its frames shown, saved as a PNG (the README's
``docs/viewer.png``).

Run against ``make serve`` (another terminal)::

    .venv/bin/python examples/viewer_screenshot.py --out docs/viewer.png

Needs the test extra's playwright and a Chromium (Debian's ``/usr/bin/chromium``, as
``make test`` installs it, or ``--chromium PATH``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from playwright.sync_api import sync_playwright

HERE = Path(__file__).resolve().parent


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--url", default="http://127.0.0.1:8000", help="the service")
    p.add_argument("--api-key", default=None)
    p.add_argument("--recording", type=Path, default=HERE / "sequences" / "hold-rod.jsonl")
    p.add_argument("--frame", type=int, default=125, help="the frame shown (default: held)")
    p.add_argument("--out", type=Path, default=Path("viewer.png"))
    p.add_argument("--chromium", default="/usr/bin/chromium")
    p.add_argument("--size", default="1280x760", help="the window, WIDTHxHEIGHT")
    args = p.parse_args()
    width, height = (int(x) for x in args.size.split("x"))
    url = f"{args.url.rstrip('/')}/viewer"
    if args.api_key:
        url += f"?api_key={args.api_key}"
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=args.chromium, headless=True)
        page = browser.new_page(viewport={"width": width, "height": height})
        page.goto(url)
        page.locator("#recording").set_input_files(str(args.recording))
        page.wait_for_function("window.cgahandViewer.ready || window.cgahandViewer.error",
                               timeout=120_000)  # fmt: skip
        error = page.evaluate("window.cgahandViewer.error")
        if error:
            raise SystemExit(f"the viewer failed: {error}")
        page.evaluate("(i) => window.cgahandViewer.show(i)", args.frame)
        page.wait_for_timeout(300)
        page.screenshot(path=str(args.out))
        browser.close()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
