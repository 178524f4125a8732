#!/usr/bin/env python
"""Film the shipped student (its ONNX export, run by the torch-free deploy runner) on stairs and on hills,
one clip after the other, into one H.264 MP4 (`make demo`).

Example:
  MUJOCO_GL=egl python scripts/demo.py --out runs/demo/student_demo.mp4
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import imageio.v2 as imageio  # noqa: E402

from legged_lbc import REPO_ROOT  # noqa: E402

CLIPS = (("stairs", "stairs:step_height=0.12,step_width=0.3,direction=up"),
         ("hills", "hills:amplitude=1.0,roughness=0.03,frequency=0.6"))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", default=str(REPO_ROOT / "export/anymal_c/student.onnx"),
                        help="policy to film (default: the shipped student's ONNX export)")
    parser.add_argument("--out", default=str(REPO_ROOT / "runs/demo/student_demo.mp4"), help="output .mp4")
    parser.add_argument("--seconds", type=float, default=6.0, help="seconds per clip")
    parser.add_argument("--fps", type=float, default=25.0, help="video frame rate")
    parser.add_argument("--width", type=int, default=640, help="frame width [pixels]")
    parser.add_argument("--height", type=int, default=480, help="frame height [pixels]")
    args = parser.parse_args(argv)
    if not Path(args.policy).is_file():
        parser.error(f"policy '{args.policy}' does not exist")
    sys.path.insert(0, str(REPO_ROOT / "scripts"))
    import play

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        clips = []
        for name, terrain in CLIPS:
            clip = Path(tmp) / f"{name}.mp4"
            code = play.main(["--policy", args.policy, "--terrain", terrain, "--seconds", str(args.seconds),
                              "--fps", str(args.fps), "--width", str(args.width), "--height", str(args.height),
                              "--video", str(clip)])
            if code:
                return code
            clips.append(clip)
        writer = imageio.get_writer(out, fps=args.fps, codec="libx264", macro_block_size=8,
                                    ffmpeg_params=["-preset", "veryfast"])
        for clip in clips:
            for frame in imageio.get_reader(clip):
                writer.append_data(frame)
        writer.close()
    print(f"wrote {out} ({len(CLIPS)} clips of {args.seconds:g} s at {args.fps:g} fps) in {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
