"""Screenshot of a web map (``sdftrack track --map``) in Debian's headless Chromium, offline.

    python docs/scripts/web_map_screenshot.py MAP.html OUT.png [--time-index K]

Every request that is not for the page is refused, so the picture shows what a
machine without a network shows (no tiles).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from playwright.sync_api import sync_playwright

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("page", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--time-index", type=int, default=None, help="slider position (default: the last time)")
    args = parser.parse_args()
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path="/usr/bin/chromium", args=FLAGS)
        page = browser.new_page(viewport={"width": 1100, "height": 800})
        page.route(lambda url: not url.startswith("file:"), lambda route: route.abort())
        page.goto(args.page.resolve().as_uri())
        page.wait_for_function("window.sdftrackMap !== undefined")
        if args.time_index is not None:
            page.evaluate(f"window.sdftrackMap.setTime({int(args.time_index)})")
        page.screenshot(path=str(args.png))
        browser.close()


if __name__ == "__main__":
    main()
