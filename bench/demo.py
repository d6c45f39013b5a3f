"""What ``lhlink demo`` reports, with the packaged scene's deck and with ideal sweeps.

The demo (the quick start's main job) records a 10 s stationary session and a
flight over the paper's sweeping pattern against the packaged mock, whose deck
works as the dataset's did (the FPGA's frames through the 2021 pulse
processor, the measured sweep noise, the card's stalls), and analyses them.
Run here twice: as packaged, and with ``pulse_processor: ideal`` (every sweep a
sensor sees becomes an angle), the baseline the frame-level deck replaces.
The mock runs on the wall clock (3x), so the figures vary a little run to run.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import tempfile
import time
from pathlib import Path

from _common import results

from lhlink.cli import demo
from lhlink.errors import LhlinkError
from lhlink.mock.scene import SCENES


def analysis(scene: Path, out: Path) -> str:
    """The demo's analysis (its tables), run with ``scene`` as the mock's."""
    packaged, demo.DEMO_SCENE = demo.DEMO_SCENE, scene
    printed = io.StringIO()
    try:
        with contextlib.redirect_stdout(printed):
            code = demo.run(argparse.Namespace(out=out, force=False, radio=False))
    except LhlinkError as e:
        raise SystemExit(f"lhlink demo with {scene.name}: {e}") from None
    finally:
        demo.DEMO_SCENE = packaged
    text = printed.getvalue()
    if code:
        raise SystemExit(f"lhlink demo exited {code}:\n{text}")
    return text[text.index("== analysing") + len("== analysing\n"):].rstrip()


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        ideal = Path(tmp) / "ideal.yaml"
        ideal.write_text(f"like: {SCENES / 'default.yaml'}\n"
                         f"system_config: {SCENES / 'default-system-config.yaml'}\n"
                         "pulse_processor: ideal\n")
        for title, scene in (("packaged scene (frames, 2021 pulse processor)", demo.DEMO_SCENE),
                             ("ideal sweeps", ideal)):
            start = time.monotonic()
            tables = analysis(scene, Path(tmp) / scene.stem)
            print(f"== lhlink demo, {title}: {time.monotonic() - start:.0f} s")
            print(tables)
            print()


if __name__ == "__main__":
    with results("demo"):
        main()
