"""Checks a `tessera report` page in a real browser (Debian's Chromium, driven by Playwright
over the DevTools protocol) and one histogram against DuckDB.

    check_report.py REPORT_DIR [--ledgers DEMO_DIR] [--screenshot PNG]

- the page loads with no console error, no page error and no request but its own file;
- every figure (each plots/*.svg and views/*.svg file has one) is present in the page and,
  on a screenshot of the element, not blank (many colours, many non-background pixels);
- with --ledgers: the action histogram in report.json equals a DuckDB query of the ledgers'
  returned labels and true costs, and the HTML caption states the same actor totals.
Prints one "... checked" line per check.
"""

import io
import json
import os
import sys
import tempfile

from PIL import Image
from playwright.sync_api import sync_playwright

CHROMIUM = "/usr/bin/chromium"
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
ACTIONS = ["stationary", "straight", "left", "right", "u_turn"]


def not_blank(png: bytes, what: str):
    im = Image.open(io.BytesIO(png)).convert("RGB")
    counts = im.getcolors(maxcolors=1 << 24)
    colours = len(counts)
    white = sum(n for n, c in counts if c == (255, 255, 255))
    ink = 1.0 - white / (im.width * im.height)
    assert colours >= 12, f"{what}: blank (only {colours} colours)"
    assert ink >= 0.02, f"{what}: blank (only {ink:.1%} non-white pixels)"
    return colours, ink


def browser_checks(report: str, screenshot: str | None):
    index = os.path.abspath(os.path.join(report, "index.html"))
    url = "file://" + index
    expected = set()
    for sub, prefix in (("plots", "plot-"), ("views", "view-")):
        d = os.path.join(report, sub)
        for name in sorted(os.listdir(d)) if os.path.isdir(d) else []:
            stem = name[: -len(".svg")]
            if sub == "views":  # views/scene-<id>-<strategy>.svg -> view-<id>-<strategy>
                stem = stem[len("scene-"):]
            expected.add(prefix + stem)
    assert expected, f"{report}: no figure files"
    errors, requests = [], []
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, args=FLAGS, headless=True,
            viewport={"width": 1280, "height": 900},
        )
        page = ctx.new_page()
        page.on("console", lambda m: errors.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
        page.on("request", lambda r: requests.append(r.url))
        page.goto(url, wait_until="load")
        page.wait_for_timeout(300)
        ids = set(page.eval_on_selector_all("figure.plot", "els => els.map(e => e.id)"))
        assert ids == expected, f"figures in the page {sorted(ids)} != files {sorted(expected)}"
        for fid in sorted(ids):
            el = page.query_selector(f"#{fid} > svg")
            assert el is not None, f"{fid}: no inline svg"
            not_blank(el.screenshot(), fid)
        if screenshot:
            page.screenshot(path=screenshot, full_page=False)
        ctx.close()
    assert requests == [url], f"requests other than the page: {[r for r in requests if r != url]}"
    assert not errors, errors
    print(f"browser: {len(ids)} figures present and not blank, no console error, no request checked")


def duckdb_checks(report: str, demo: str):
    import duckdb

    with open(os.path.join(report, "report.json")) as f:
        rep = json.load(f)
    hist = next(h for h in rep["histograms"] if h["key"] == "action")
    assert hist["bins"] == ACTIONS, hist["bins"]
    with open(os.path.join(report, "index.html")) as f:
        html = f.read()
    con = duckdb.connect()
    for series in hist["series"]:
        s = series["strategy"]
        base = os.path.join(demo, s, "ledger")
        rows = con.execute(
            f"""
            WITH actors AS (
              SELECT scene_id, track_id, any_value(action) AS action
              FROM read_parquet('{base}/_labels/*.parquet') GROUP BY scene_id, track_id
            )
            SELECT action, count(*) FROM actors GROUP BY action ORDER BY action
            """
        ).fetchall()
        cost = con.execute(f"SELECT sum(true_cost) FROM read_parquet('{base}/*.parquet')").fetchone()[0]
        counts = [0] * len(ACTIONS)
        for action, n in rows:
            counts[action] += n
        assert series["counts"] == counts, (s, series["counts"], counts)
        assert abs(series["cost"] - cost) < 1e-9, (s, series["cost"], cost)
        for got, n in zip(series["per_cost"], counts):
            assert abs(got - n / cost) < 1e-12, (s, got, n / cost)
        caption = f"{s} {sum(counts)} actors for {cost:.0f}"
        assert caption in html, f"the page does not say '{caption}'"
    print(f"duckdb: action histogram of {len(hist['series'])} strategies checked")


def main() -> int:
    args = sys.argv[1:]
    report = args.pop(0)
    demo = screenshot = None
    while args:
        flag = args.pop(0)
        if flag == "--ledgers":
            demo = args.pop(0)
        elif flag == "--screenshot":
            screenshot = args.pop(0)
        else:
            raise SystemExit(f"unknown argument {flag}")
    browser_checks(report, screenshot)
    if demo:
        duckdb_checks(report, demo)
    return 0


if __name__ == "__main__":
    sys.exit(main())
