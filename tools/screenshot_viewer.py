"""Make docs/images/live-view.png: the demo's live view in rerun, rendered headless.

Steps (the project's own tooling end to end):

1. ``circumsense demo --fast --save-rrd`` writes the live view of a simulated run that
   ends while unit 2 is in intrusion and the robot is bent (seed 0, 10.5 s);
2. a headless rerun viewer (software Vulkan: Debian ``mesa-vulkan-drivers libvulkan1``)
   opens the recording, the time cursor is put on the last frame, and the viewer
   saves a screenshot (``rerun.experimental.ViewerClient``);
3. the PNG is reduced to a 256-colour palette so it stays under 500 kB.

Usage: ``python tools/screenshot_viewer.py [--out docs/images/live-view.png] [--seconds 10.5]``
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/images/live-view.png"))
    ap.add_argument("--seconds", type=float, default=10.5, help="simulated duration; the shot shows its end")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--width", type=int, default=1600, help="width of the final PNG, px")
    args = ap.parse_args()

    from PIL import Image
    from rerun.experimental import ViewerClient

    from circumsense.viz.rerun_viewer import _free_port, rerun_binary

    with tempfile.TemporaryDirectory() as tmp:
        rrd = Path(tmp) / "live.rrd"
        subprocess.run([sys.executable, "-m", "circumsense", "demo", "--fast", "--quiet", "--seconds",
                        str(args.seconds), "--seed", str(args.seed), "--out", str(Path(tmp) / "demo"),
                        "--save-rrd", str(rrd)], check=True)
        client = ViewerClient.spawn(headless=True, port=_free_port(), executable_path=rerun_binary(),
                                    hide_welcome_screen=True)
        try:
            client.open(str(rrd.resolve()))
            t_end = time.monotonic() + 60
            while client.get_state().loading and time.monotonic() < t_end:
                time.sleep(0.2)
            last_frame_s = round(args.seconds * 100 - 1) / 100
            client.set_time("device_time", duration=last_frame_s, play_state="paused")
            time.sleep(2.0)  # let the software rasteriser paint a few frames (and the start-up toasts fade)
            raw = Path(tmp) / "raw.png"
            client.save_screenshot(str(raw.resolve()))
        finally:
            client.quit()
        img = Image.open(raw).convert("RGB")
        if img.width > args.width:
            img = img.resize((args.width, round(img.height * args.width / img.width)), Image.Resampling.LANCZOS)
        img = img.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        img.save(args.out, optimize=True)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1024:.0f} kB, {img.width}x{img.height})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
