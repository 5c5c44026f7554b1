"""Label Studio round trip against a real server (tests/integration/labeltools.rs).

Starts `label-studio` on 127.0.0.1 (a free port) with its default SQLite database in a temp
dir and a user/token made from the environment, creates a project with Tessera's labeling
config, imports Tessera's tasks, submits the simulated oracle's answers as annotations
through `label-studio-sdk` (the boxes converted to percent here, independently of Tessera's
Rust transform), exports the project through the API, and writes to OUT:

* export.json          the server's JSON export;
* export-missing.json  the same with one task's annotation removed (a scene not answered);
* export-outside.json  the same with one box moved far from every requested region;
* timing.json          {"server_start_s": …, "round_trip_s": …}.

The server is killed at the end, whatever happens (watchdog: STARTUP_WATCHDOG_S).
Usage: label_studio_roundtrip.py TASKS.json CONFIG.xml ANSWERS.parquet OUT
"""

import copy
import ctypes
import json
import math
import os
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import pyarrow.parquet as pq
from label_studio_sdk import LabelStudio

STARTUP_WATCHDOG_S = 600  # a watchdog for a first start (migrations) on a busy 2-core machine


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(data_dir, port, token, log):
    bin_dir = Path(sys.executable).parent
    env = dict(os.environ)
    env.update(
        {
            "LABEL_STUDIO_BASE_DATA_DIR": str(data_dir),
            "LABEL_STUDIO_USERNAME": "tessera@example.com",
            "LABEL_STUDIO_PASSWORD": secrets.token_hex(12),
            "LABEL_STUDIO_USER_TOKEN": token,
            "LABEL_STUDIO_ENABLE_LEGACY_API_TOKEN": "true",
            # No traffic off this machine: no error reporting, update check or analytics.
            "SENTRY_DSN": "",
            "FRONTEND_SENTRY_DSN": "",
            "LATEST_VERSION_CHECK": "false",
            "COLLECT_ANALYTICS": "false",
        }
    )
    cmd = [str(bin_dir / "label-studio"), "start", "--no-browser", "--host", "127.0.0.1", "--port", str(port)]
    return subprocess.Popen(
        cmd, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True, preexec_fn=die_with_parent
    )


def die_with_parent():
    """The server gets SIGKILL when this script dies, however it dies (a watchdog's kill
    included): Linux's PR_SET_PDEATHSIG. The `finally` below stops it in every other case."""
    PR_SET_PDEATHSIG = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def wait_healthy(proc, url):
    start = time.monotonic()
    while time.monotonic() - start < STARTUP_WATCHDOG_S:
        if proc.poll() is not None:
            raise RuntimeError(f"label-studio exited with {proc.returncode} before it answered")
        try:
            with urllib.request.urlopen(url + "/health", timeout=5) as r:
                if r.status == 200:
                    return time.monotonic() - start
        except OSError:
            pass
        time.sleep(1)
    raise RuntimeError(f"watchdog: label-studio did not answer /health in {STARTUP_WATCHDOG_S} s")


def percent_rect(frame, x, y, length, width, heading):
    """Label Studio's rotated rectangle for a BEV box (see docs/labeling-tools.md)."""
    ppm = frame["pixels_per_metre"]
    w_px, h_px = frame["width_px"], frame["height_px"]
    cu, cv = (x - frame["x_min"]) * ppm, (frame["y_max"] - y) * ppm
    phi = -heading  # clockwise on screen, image y pointing down
    ln, wd = length * ppm, width * ppm
    # The unrotated top-left corner: centre − ln/2·(cos φ, sin φ) − wd/2·(−sin φ, cos φ).
    u0 = cu - ln / 2 * math.cos(phi) + wd / 2 * math.sin(phi)
    v0 = cv - ln / 2 * math.sin(phi) - wd / 2 * math.cos(phi)
    return {
        "x": u0 / w_px * 100,
        "y": v0 / h_px * 100,
        "width": ln / w_px * 100,
        "height": wd / h_px * 100,
        "rotation": math.degrees(phi) % 360,
    }


def oracle_by_scene(path):
    """One box per actor per scene (the oracle lists an actor once per region it touches)."""
    out = {}
    for r in pq.read_table(path).to_pylist():
        out.setdefault(r["scene_id"], {})[r["track_id"]] = r
    return out


CLASSES = ["vehicle", "pedestrian", "cyclist"]  # the default [classes] names


def class_name(value):
    """A labels row's class: a name (labels version 2), or a version-1 code."""
    return value if isinstance(value, str) else CLASSES[value]

ACTION_NAMES = {0: "stationary", 1: "straight", 2: "left", 3: "right", 4: "u_turn"}


def results_for(task_data, actors):
    frame = task_data["frame"]
    res = []
    for track, r in sorted(actors.items()):
        value = percent_rect(frame, r["x"], r["y"], r["length"], r["width"], r["heading"])
        value["rectanglelabels"] = [class_name(r["class"])]
        box = {
            "id": f"track-{track}",
            "from_name": "label",
            "to_name": "image",
            "type": "rectanglelabels",
            "original_width": round(frame["width_px"]),
            "original_height": round(frame["height_px"]),
            "image_rotation": 0,
            "value": value,
        }
        res.append(box)
        if r.get("action") is not None:
            # The per-region action choice: the box's geometry, its id, from_name "action".
            choice = dict(box, from_name="action", type="choices")
            choice["value"] = {k: v for k, v in value.items() if k != "rectanglelabels"}
            choice["value"]["choices"] = [ACTION_NAMES[r["action"]]]
            res.append(choice)
    return res


def far_point(data):
    """A point of the scene farthest from every requested region (the cell centre that is)."""
    f, regs = data["frame"], data["regions"]
    cw = regs[0]["x_max"] - regs[0]["x_min"]
    ch = regs[0]["y_max"] - regs[0]["y_min"]
    best, best_d = None, -1.0
    y = f["y_min"] + ch / 2
    while y < f["y_max"]:
        x = f["x_min"] + cw / 2
        while x < f["x_max"]:
            d = min(
                math.hypot(max(r["x_min"] - x, x - r["x_max"], 0), max(r["y_min"] - y, y - r["y_max"], 0))
                for r in regs
            )
            if d > best_d:
                best, best_d = (x, y), d
            x += cw
        y += ch
    return best, best_d


def main():
    tasks_path, config_path, answers_path, out = sys.argv[1:5]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tasks = json.loads(Path(tasks_path).read_text())
    answers = oracle_by_scene(answers_path)
    token = secrets.token_hex(20)
    with tempfile.TemporaryDirectory(prefix="tessera-ls-") as tmp:
        port = free_port()
        url = f"http://127.0.0.1:{port}"
        log = open(Path(tmp) / "server.log", "w")
        proc = start_server(Path(tmp) / "data", port, token, log)
        try:
            started = wait_healthy(proc, url)
            t0 = time.monotonic()
            ls = LabelStudio(base_url=url, api_key=token)
            project = ls.projects.create(title="tessera round trip", label_config=Path(config_path).read_text())
            ls.projects.import_tasks(id=project.id, request=tasks)
            served = list(ls.tasks.list(project=project.id))
            assert len(served) == len(tasks), f"{len(served)} tasks served, {len(tasks)} imported"
            for t in served:
                actors = answers.get(t.data["scene_id"], {})
                ls.annotations.create(id=t.id, result=results_for(t.data, actors), was_cancelled=False)
            export = ls.projects.exports.as_json(project.id, timeout=300)
            round_trip = time.monotonic() - t0
        except BaseException:
            log.flush()
            sys.stderr.write((Path(tmp) / "server.log").read_text()[-4000:])
            raise
        finally:
            try:
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait(timeout=30)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
            log.close()
    (out / "export.json").write_text(json.dumps(export, indent=1))
    # One scene left unanswered: its task's annotation removed.
    missing = copy.deepcopy(export)
    missing[0]["annotations"] = []
    (out / "export-missing.json").write_text(json.dumps(missing))
    # One box drawn far from every requested region of its scene.
    outside = copy.deepcopy(export)
    task = next(t for t in outside if t["annotations"] and t["annotations"][0]["result"])
    (x, y), d = far_point(task["data"])
    r = task["annotations"][0]["result"][0]
    r["value"].update(percent_rect(task["data"]["frame"], x, y, 1.0, 1.0, 0.0))
    (out / "export-outside.json").write_text(json.dumps(outside))
    (out / "timing.json").write_text(
        json.dumps({"server_start_s": started, "round_trip_s": round_trip, "outside_by_m": d})
    )
    print(json.dumps({"tasks": len(export), "server_start_s": round(started, 1), "round_trip_s": round(round_trip, 1)}))


if __name__ == "__main__":
    main()
