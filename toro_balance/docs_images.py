"""Regenerate the README's pictures: ``python -m toro_balance.docs_images [OUT_DIR]``.

Writes ``box_lift_replay.png`` (a headless chromium screenshot of a 1 s ``box_lift``
replay at its default camera; skipped with a note when chromium is not installed) and
the paper-style figure of each experiment (``NAME.png`` for the scenarios of
``FIGURES``) into OUT_DIR (``docs/images`` by default).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

FIGURES = (
    "redundancy_left",
    "redundancy_right",
    "box_lift",
    "tracking",
    "mats_kick",
    "single_support",
    "lift_foot_with_bar",
    "hand_on_bar",
    "push_then_recover",
)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0] if args else "docs/images")
    out.mkdir(parents=True, exist_ok=True)
    cli = [sys.executable, "-m", "toro_balance.cli", "run"]
    for name in FIGURES:
        plot = out / f"{name}.png"
        subprocess.run([*cli, name, "--plot", str(plot)], check=True, capture_output=True)
        print(f"wrote {plot}")
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        print("chromium not found: box_lift_replay.png not regenerated")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        html = Path(tmp) / "box_lift.html"
        subprocess.run([*cli, "box_lift", "--duration", "1.0", "--html", str(html)], check=True)
        shot = out / "box_lift_replay.png"
        subprocess.run(
            [
                browser,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--use-gl=swiftshader",
                "--enable-unsafe-swiftshader",
                "--no-first-run",
                f"--user-data-dir={Path(tmp) / 'profile'}",
                "--window-size=800,600",
                "--virtual-time-budget=5000",
                f"--screenshot={shot}",
                html.as_uri(),
            ],
            check=True,
            capture_output=True,
            timeout=120,
        )
        print(f"wrote {shot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
