"""The Dagster UI in a real browser: headless Chromium (Debian's /usr/bin/chromium, driven by Playwright; no
browser download) opens the UI that `dagster dev` serves (tests/dagster_server.py) for a folder holding
every task of task_specs/ plus the pick_box fixture, sees every task group in the asset lineage, clicks
"Materialize all" on the pick_box group's lineage (filtered to its task_spec and workcell), and waits until
that run succeeds (GraphQL) and the graph shows both assets materialized. The screenshot goes to the
test's tmp dir and a copy to runs/ui_screenshot.png ($YOTO_RUNS if set).
"""
from __future__ import annotations

import os
import re
import time
import urllib.parse
from pathlib import Path

import pytest

from assets_defs.factory import load_task_folder
from dagster_server import LOCATION, REPO, dagster_dev, make_specs_folder
from yoto_pipeline.artifacts import atomic_write_bytes

pytestmark = pytest.mark.slow

CHROMIUM = Path("/usr/bin/chromium")
GROUP = "pick_box"
MATERIALIZE = [f"{GROUP}/task_spec", f"{GROUP}/workcell"]


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api",
                                   reason="playwright is not installed (pip install -e '.[test]')")
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} not found: run `make setup` (scripts/install_system_deps.sh installs the "
                    "Debian packages chromium and chromium-driver)")
    with sync_api.sync_playwright() as pw:
        # Playwright passes --no-sandbox itself (chromium_sandbox defaults to False), which root needs.
        chromium = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True)
        try:
            yield chromium
        finally:
            chromium.close()


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    work = tmp_path_factory.mktemp("dagster_ui")
    repo_tasks = tuple(t.path.stem for t in load_task_folder(REPO / "task_specs").tasks)
    specs = make_specs_folder(work / "task_specs", repo_tasks=repo_tasks, fixture_tasks=(GROUP,))
    with dagster_dev(work, specs) as running:
        yield running


def _open(page, url: str, server) -> None:
    response = page.goto(url, wait_until="domcontentloaded", timeout=60_000)
    if response is None or not response.ok:
        server.fail(f"GET {url} answered {response.status if response else 'nothing'}")


def test_ui_shows_every_group_and_materializes_one(server, browser, tmp_path):
    expected = {t.name for t in load_task_folder(server.specs).tasks} | {"summary"}  # + the cross-task summary
    assert GROUP in expected and len(expected) >= 2, expected
    assert set(server.groups()) == expected  # what the server serves, before asking the UI

    page = browser.new_page(viewport={"width": 1600, "height": 1400})
    # The UI greets a new instance on localhost with a newsletter dialog that covers the page; a browser
    # that dismissed it once keeps "communityNux" in localStorage (dagster-webserver's NUX/CommunityNux.tsx).
    page.add_init_script("window.localStorage.setItem('communityNux', '\"1\"')")
    page.add_locator_handler(page.get_by_role("button", name="Skip"), lambda skip: skip.click())
    page.set_default_timeout(60_000)
    shots = tmp_path / "screenshots"
    shots.mkdir()
    try:
        # 1. The global asset lineage draws one box per group, named after the task.
        _open(page, f"{server.base_url}/asset-groups", server)
        graph = page.locator("svg foreignObject")
        for name in sorted(expected):
            graph.get_by_text(name, exact=True).first.wait_for(state="visible")
        fetching = page.get_by_text("fetching statuses")
        server.wait_for("the lineage to load every group's asset statuses", lambda: fetching.count() == 0, timeout=60)
        page.screenshot(path=str(shots / "lineage_all_groups.png"))
        page.set_viewport_size({"width": 1400, "height": 800})  # one small group: a tighter picture

        # 2. The pick_box group, filtered to the assets that exist for every task today; "Materialize all"
        #    launches exactly what the graph shows.
        selection = " or ".join(f'key:"{key}"' for key in MATERIALIZE)
        group_url = (f"{server.base_url}/locations/{LOCATION}/asset-groups/{GROUP}/lineage~"
                     f"{urllib.parse.quote(selection, safe='')}/")
        runs_before = set(server.run_ids())
        _open(page, group_url, server)
        for key in MATERIALIZE:
            graph.get_by_text(key.split("/")[1], exact=True).first.wait_for(state="visible")
        # the button's accessible name carries its icon's ligature too: match the end of it
        page.get_by_role("button", name=re.compile(r"Materialize all$")).click()

        new = server.wait_for("the run launched from the UI to appear",
                              lambda: set(server.run_ids()) - runs_before, timeout=60)
        assert len(new) == 1, new
        run_id = new.pop()
        run = server.graphql("query($id: ID!) { runOrError(runId: $id) { ... on Run { assetSelection { path } } } }",
                             {"id": run_id})["runOrError"]
        assert sorted("/".join(k["path"]) for k in run["assetSelection"]) == sorted(MATERIALIZE)
        t0 = time.monotonic()
        assert server.wait_run(run_id, timeout=240) == "SUCCESS"
        run_s = time.monotonic() - t0
        for key in MATERIALIZE:
            latest = server.latest_materialization(key.split("/"))
            assert latest is not None and latest["runId"] == run_id, key

        # 3. The UI catches up (live data polls every 2 s): both nodes say "Materialized".
        status = page.get_by_text("Materialized", exact=True)
        server.wait_for("the UI to show both assets materialized", lambda: status.count() >= 2, timeout=60)
        page.wait_for_timeout(500)  # let the last node finish its transition before the picture
        shot = shots / "pick_box_materialized.png"
        page.screenshot(path=str(shot))
    except Exception:
        page.screenshot(path=str(shots / "failure.png"))
        print(f"browser screenshot on failure: {shots / 'failure.png'}")
        raise
    finally:
        page.close()

    png = shot.read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    runs_root = Path(os.environ.get("YOTO_RUNS") or REPO / "runs")
    atomic_write_bytes(runs_root / "ui_screenshot.png", png)
    print(f"screenshots: {shots}; copy: {runs_root / 'ui_screenshot.png'}; run {run_id} took {run_s:.1f} s")
