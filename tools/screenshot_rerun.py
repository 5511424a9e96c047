"""Development-time: PNG screenshots of the Rerun web viewer on a paper run, rendered headless.

Needs (not runtime or test dependencies of vsbot): Debian's chromium (``apt-get install -y chromium``) and
playwright from PyPI (``pip install playwright``; its own browsers are not used, /usr/bin/chromium is).

    .venv/bin/vsbot paper --out /tmp/paper --cases payload_vsc
    .venv/bin/python tools/screenshot_rerun.py /tmp/paper/payload_vsc/telemetry.rrd docs/

It serves the recording with ``rerun --web-viewer`` (the viewer's own HTTP server and gRPC proxy, on free
ports), opens it in headless chromium with WebGL on SwiftShader (software rendering, no GPU here) and
saves ``rerun_paper_map.png`` (the whole layout: map, state, error plots) and ``rerun_paper_errors.png``
(the same recording with a blueprint of paper 1's error plots and torques alone).
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rerun.blueprint as rrb

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from groundstation.rerun_view import APPLICATION_ID  # noqa: E402
from protocol import telemetry as tm  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
GL_ARGS = ["--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def errors_blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Grid(
            rrb.TimeSeriesView(origin=tm.ENTITY_POSTURE_ERRORS, name="posture error p_ec: x_ec, y_ec [m], θ_ec [rad]"),
            rrb.TimeSeriesView(origin=tm.ENTITY_VELOCITY_ERRORS, name="velocity error q_e: v_e [m/s], w_e [rad/s]"),
            rrb.TimeSeriesView(origin=tm.ENTITY_SLIDING, name="sliding surface s1, s2"),
            rrb.TimeSeriesView(origin=tm.ENTITY_TORQUES, name="wheel torques [N·m]"),
            grid_columns=2,
        ),
        collapse_panels=True,
    )


def shoot(files: list[str], png: Path, wait_s: float, size: tuple[int, int]) -> None:
    from playwright.sync_api import sync_playwright

    web, grpc = free_port(), free_port()
    viewer = subprocess.Popen(
        [str(Path(sys.executable).with_name("rerun")), "--web-viewer", "--web-viewer-port", str(web),
         "--port", str(grpc), "--bind", "127.0.0.1", "--renderer", "webgl", *files],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        start_new_session=True,  # the rerun launcher starts the viewer binary as its child: stop the group
    )  # fmt: skip
    try:
        time.sleep(3)
        if viewer.poll() is not None:
            raise SystemExit(f"rerun --web-viewer exited: {viewer.stderr.read().strip()[-400:]}")
        url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp://127.0.0.1:{grpc}/proxy&renderer=webgl"
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=GL_ARGS)
            page = browser.new_page(viewport={"width": size[0], "height": size[1]})
            messages: list[str] = []
            page.on("console", lambda m: messages.append(f"{m.type}: {m.text}"))
            page.goto(url)
            time.sleep(wait_s)
            page.screenshot(path=str(png))
            browser.close()
        errors = [m for m in messages if m.startswith("error")]
        sys.stdout.write(f"wrote {png} ({len(messages)} console messages, {len(errors)} errors)\n")
        for line in errors[:5]:
            sys.stdout.write(f"  {line[:200]}\n")
    finally:
        os.killpg(viewer.pid, signal.SIGTERM)
        viewer.wait(timeout=10)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rrd", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--wait", type=float, default=25.0, help="seconds for the viewer to load and draw")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    shoot([str(args.rrd)], args.out / "rerun_paper_map.png", args.wait, (1600, 1000))
    with tempfile.TemporaryDirectory() as tmp:
        rbl = Path(tmp) / "errors.rbl"
        errors_blueprint().save(APPLICATION_ID, str(rbl))
        shoot([str(args.rrd), str(rbl)], args.out / "rerun_paper_errors.png", args.wait, (1600, 1000))
    return 0


if __name__ == "__main__":
    sys.exit(main())
