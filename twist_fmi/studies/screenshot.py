"""A screenshot of a report page's first screen, in headless Chromium (Debian's ``chromium``).

``python -m twist_fmi.studies.screenshot build/report/index.html build/report/first-screen.png``
writes what a reader sees first, at 1400 x 900 px by default (the size the report's first screen
is laid out for). The browser runs with no network of its own: the flags below keep it from
calling home (its update, sync and background services), and the page itself needs none.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from twist_fmi.core.errors import TwistFmiError

#: The first screen the report is laid out for [px].
WIDTH, HEIGHT = 1400, 900
#: Headless, as root, with no background network (without these, Chromium's own connections are
#: refused many at a time by a closed network).
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-default-apps", "--disable-extensions", "--hide-scrollbars", "--mute-audio")
INSTALL = "apt-get install chromium chromium-driver"


def chromium() -> str:
    """The Chromium executable: ``$TWIST_FMI_CHROMIUM``, else ``chromium`` (Debian) or ``chromium-browser``
    on the PATH. Raises TwistFmiError naming the install command when there is none."""
    env = os.environ.get("TWIST_FMI_CHROMIUM")
    for name in ([env] if env else []) + ["chromium", "chromium-browser"]:
        path = shutil.which(name)
        if path:
            return path
    raise TwistFmiError(f"chromium: not found on the PATH (nor $TWIST_FMI_CHROMIUM); install it: {INSTALL}")


def screenshot(page, png, width: int = WIDTH, height: int = HEIGHT, timeout: float = 60.0) -> Path:
    """Write a PNG of the first ``width`` x ``height`` px of ``page`` (an HTML file) to ``png``.

    Raises
    ------
    TwistFmiError
        No Chromium, no such page, or Chromium failed or wrote nothing (its message is in the error).
    """
    page, png = Path(page).resolve(), Path(png).resolve()
    if not page.is_file():
        raise TwistFmiError(f"page: {page} is not a file")
    if not (width > 0 and height > 0):
        raise TwistFmiError(f"width, height: expected sizes > 0 [px], got {width} x {height}")
    exe = chromium()
    png.parent.mkdir(parents=True, exist_ok=True)
    tmp = png.with_name(png.name + ".part.png")
    with tempfile.TemporaryDirectory(prefix="twist-fmi-chromium-") as profile:
        cmd = [exe, *FLAGS, f"--user-data-dir={profile}", f"--window-size={width},{height}",
               f"--screenshot={tmp}", page.as_uri()]
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            raise TwistFmiError(f"chromium: no screenshot of {page} within {timeout:g} s") from None
    if p.returncode != 0 or not tmp.is_file() or tmp.stat().st_size == 0:
        tail = (p.stderr or "").strip().splitlines()[-3:]
        raise TwistFmiError(f"chromium: no screenshot of {page} (exit code {p.returncode}): {' | '.join(tail)}")
    os.replace(tmp, png)
    return png


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="python -m twist_fmi.studies.screenshot", description=__doc__.split("\n")[0])
    ap.add_argument("page", help="an HTML file, e.g. build/report/index.html")
    ap.add_argument("png", help="the PNG to write, e.g. build/report/first-screen.png")
    ap.add_argument("--width", type=int, default=WIDTH)
    ap.add_argument("--height", type=int, default=HEIGHT)
    ap.add_argument("--optional", action="store_true",
                    help="without Chromium, say so and exit 0 (make report: the picture is a bonus there)")
    a = ap.parse_args(argv)
    if a.optional:
        try:
            chromium()
        except TwistFmiError as exc:
            print(f"no screenshot of the first screen: {exc}")
            return 0
    try:
        print(screenshot(a.page, a.png, a.width, a.height))
    except TwistFmiError as exc:
        print(f"twist-fmi: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
