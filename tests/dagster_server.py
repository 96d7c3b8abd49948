"""A real `dagster dev` for the server and browser tests, and a small GraphQL client for it.

`dagster_dev(workdir, specs)` starts `dagster dev -w workspace.yaml` from the repository root (the
workspace's working_directory "." is resolved against the current directory) on 127.0.0.1 and a free
port, with a temporary DAGSTER_HOME (deploy/dagster.sqlite.yaml), YOTO_TASK_SPECS=specs and
YOTO_RUNS=workdir/runs, waits until the code location has loaded, and on exit shuts the whole process
group down. Every timeout or GraphQL error raises AssertionError with the tail of the server's log, so a
failure in CI says what the server was doing.

Used by tests/test_dagster_server.py and tests/test_ui_browser.py (each module starts its own server:
a server shared across the session would idle through the rest of the suite on a 2-core machine).
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, NoReturn, TypeVar

REPO = Path(__file__).resolve().parents[1]
WORKSPACE = REPO / "workspace.yaml"
WORKCELL = REPO / "task_specs" / "workcell.yaml"
PICK_BOX = REPO / "tests" / "fixtures" / "pick_box.yaml"
SQLITE_INSTANCE = REPO / "deploy" / "dagster.sqlite.yaml"
LOCATION = "assets_defs"          # workspace.yaml loads the python module assets_defs: the location's name
REPOSITORY = "__repository__"     # the repository a Definitions object becomes
ASSET_JOB = "__ASSET_JOB"         # the implicit job the UI launches asset selections with
TERMINAL = {"SUCCESS", "FAILURE", "CANCELED"}
BIND_ERROR = "address already in use"  # how uvicorn reports a port taken between free_port() and bind

T = TypeVar("T")


# --------------------------------------------------------------------------- task folders

def fixture_task_text(name: str = "pick_box") -> str:
    """tests/fixtures/pick_box.yaml for a folder that holds workcell.yaml beside it, named `name`."""
    text = PICK_BOX.read_text()
    old = "workcell: ../../task_specs/workcell.yaml"
    assert old in text, f"{PICK_BOX}: expected the line {old!r}"
    text = text.replace(old, "workcell: workcell.yaml")
    if name != "pick_box":
        assert "name: pick_box\n" in text, f"{PICK_BOX}: expected the line 'name: pick_box'"
        text = text.replace("name: pick_box\n", f"name: {name}\n")
    return text


def make_specs_folder(folder: Path, *, repo_tasks: tuple[str, ...] = (), fixture_tasks: tuple[str, ...] = ()) -> Path:
    """A task folder: the shared workcell, copies of task_specs/<t>.yaml, and fixture copies named as given."""
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(WORKCELL, folder / "workcell.yaml")
    for task in repo_tasks:
        shutil.copy(REPO / "task_specs" / f"{task}.yaml", folder / f"{task}.yaml")
    for task in fixture_tasks:
        (folder / f"{task}.yaml").write_text(fixture_task_text(task))
    return folder


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _restore_signals() -> None:
    # A shell that starts jobs without job control (CI, `cmd &`) hands them SIGINT ignored; dagster dev
    # maps SIGTERM onto SIGINT's handler, so it would ignore both and never shut down cleanly.
    os.setsid()
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _group_pids(pgid: int) -> list[int]:
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":  # fields: state, ppid, pgrp, ...
            pids.append(int(stat.parent.name))
    return pids


# --------------------------------------------------------------------------- the server

@dataclass
class DagsterDev:
    base_url: str
    home: Path
    specs: Path
    runs: Path
    log_path: Path
    proc: subprocess.Popen
    timings: dict[str, Any] = field(default_factory=dict)

    # ----- diagnostics

    def log_tail(self, lines: int = 120) -> str:
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError as exc:
            return f"(no log: {exc})"
        return "\n".join(text.splitlines()[-lines:])

    def fail(self, message: str) -> NoReturn:
        raise AssertionError(f"{message}\n----- dagster dev log {self.log_path} (last lines) -----\n"
                             f"{self.log_tail()}")

    def wait_for(self, what: str, probe: Callable[[], T | None], timeout: float, interval: float = 0.5) -> T:
        """Poll `probe` until it returns something truthy; fail naming `what` after `timeout` seconds."""
        deadline, last_error = time.monotonic() + timeout, None
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                self.fail(f"dagster dev exited with code {self.proc.returncode} while waiting for {what}")
            if BIND_ERROR in self.log_tail(400).lower():  # the webserver died; dagster dev itself stays up
                self.fail(f"the webserver could not bind {self.base_url} ({BIND_ERROR}) while waiting for {what}")
            try:
                value = probe()
            except (urllib.error.URLError, ConnectionError, TimeoutError, OSError) as exc:
                value, last_error = None, exc  # the server is not up yet, or restarting a process
            if value:
                return value
            time.sleep(interval)
        self.fail(f"timed out after {timeout:.0f} s waiting for {what}"
                  + (f" (last connection error: {last_error})" if last_error else ""))

    # ----- GraphQL

    def graphql(self, query: str, variables: dict[str, Any] | None = None, timeout: float = 60) -> dict:
        body = json.dumps({"query": query, "variables": variables or {}}).encode()
        request = urllib.request.Request(f"{self.base_url}/graphql", data=body,
                                         headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(request, timeout=timeout) as response:
                payload = json.loads(response.read())
        except urllib.error.HTTPError as exc:
            self.fail(f"GraphQL HTTP {exc.code}: {exc.read()[:2000]!r}\nquery: {query}")
        if payload.get("errors"):
            self.fail(f"GraphQL errors: {json.dumps(payload['errors'], indent=1)[:4000]}\nquery: {query}")
        return payload["data"]

    def location_entry(self) -> dict:
        data = self.graphql(LOCATION_QUERY, timeout=10)["workspaceOrError"]
        if data["__typename"] != "Workspace":
            self.fail(f"workspaceOrError: {data}")
        entries = {e["name"]: e for e in data["locationEntries"]}
        if LOCATION not in entries:
            self.fail(f"code location {LOCATION!r} not in the workspace: {sorted(entries)}")
        return entries[LOCATION]

    def wait_loaded(self, timeout: float = 180) -> dict:
        """Wait until the code location is LOADED; fail with its Python error if it loaded as an error."""
        entry = self.wait_for(f"code location {LOCATION} to load",
                              lambda: (e := self.location_entry())["loadStatus"] == "LOADED" and e, timeout)
        loaded = entry["locationOrLoadError"]
        if loaded is None or loaded["__typename"] != "RepositoryLocation":
            self.fail(f"code location {LOCATION} failed to load: {json.dumps(loaded, indent=1)}")
        return entry

    def reload(self, timeout: float = 180) -> dict:
        """reloadRepositoryLocation, then wait until the new code has loaded."""
        t0 = time.monotonic()
        result = self.graphql(RELOAD_MUTATION, {"name": LOCATION}, timeout=timeout)["reloadRepositoryLocation"]
        if result["__typename"] != "WorkspaceLocationEntry":
            self.fail(f"reloadRepositoryLocation answered {json.dumps(result)}")
        entry = self.wait_loaded(timeout - (time.monotonic() - t0))
        self.timings.setdefault("reload_s", []).append(round(time.monotonic() - t0, 1))
        return entry

    def asset_nodes(self, group: str | None = None) -> list[dict]:
        variables = {"group": {"groupName": group, "repositoryLocationName": LOCATION,
                               "repositoryName": REPOSITORY}} if group else {}
        return self.graphql(ASSET_NODES_QUERY, variables)["assetNodes"]

    def groups(self) -> dict[str, list[str]]:
        out: dict[str, list[str]] = {}
        for node in self.asset_nodes():
            out.setdefault(node["groupName"], []).append("/".join(node["assetKey"]["path"]))
        return out

    def launch_assets(self, asset_paths: list[list[str]], job: str = ASSET_JOB, in_process: bool = True) -> str:
        """launchRun of an asset selection. in_process: run the steps inside the run worker instead of one
        subprocess per step (the default executor), which saves a code-location import per step."""
        run_config = {"execution": {"config": {"in_process": {}}}} if in_process else {}
        params = {"selector": {"repositoryLocationName": LOCATION, "repositoryName": REPOSITORY,
                               "jobName": job, "assetSelection": [{"path": p} for p in asset_paths]},
                  "runConfigData": run_config}
        result = self.graphql(LAUNCH_MUTATION, {"executionParams": params})["launchRun"]
        if result["__typename"] != "LaunchRunSuccess":
            self.fail(f"launchRun of {asset_paths} answered {json.dumps(result, indent=1)}")
        return result["run"]["runId"]

    def run_status(self, run_id: str) -> str:
        run = self.graphql(RUN_QUERY, {"runId": run_id}, timeout=20)["runOrError"]
        if run["__typename"] != "Run":
            self.fail(f"runOrError({run_id}): {run}")
        return run["status"]

    def run_errors(self, run_id: str) -> str:
        events = self.graphql(RUN_EVENTS_QUERY, {"runId": run_id})["logsForRun"]
        lines = []
        for e in events.get("events", []):
            if e.get("level") in ("ERROR", "CRITICAL") or e["__typename"].endswith("FailureEvent"):
                lines.append(f"{e['__typename']}: {e.get('message', '')}"
                             + (f"\n{e['error']['message']}" if e.get("error") else ""))
        return "\n".join(lines) or "(no error events)"

    def wait_run(self, run_id: str, timeout: float = 240) -> str:
        """Wait for the run to finish; fail with its error events unless it succeeded."""
        t0 = time.monotonic()
        status = self.wait_for(f"run {run_id} to finish",
                               lambda: (s := self.run_status(run_id)) in TERMINAL and s, timeout, interval=1.0)
        if status != "SUCCESS":
            self.fail(f"run {run_id} ended {status}:\n{self.run_errors(run_id)}")
        self.timings.setdefault("runs_s", []).append(round(time.monotonic() - t0, 1))
        return status

    def run_ids(self) -> list[str]:
        runs = self.graphql(RUNS_QUERY)["runsOrError"]
        if runs["__typename"] != "Runs":
            self.fail(f"runsOrError: {runs}")
        return [r["runId"] for r in runs["results"]]

    def latest_materialization(self, asset_path: list[str]) -> dict | None:
        node = self.graphql(LATEST_MATERIALIZATION_QUERY, {"key": {"path": asset_path}})["assetNodeOrError"]
        if node["__typename"] != "AssetNode":
            self.fail(f"assetNodeOrError({asset_path}): {node}")
        mats = node["assetMaterializations"]
        return mats[0] if mats else None

    # ----- shutdown

    def stop(self, timeout: float = 45) -> list[int]:
        """SIGTERM to dagster dev (it stops the webserver, daemon and code server), then SIGKILL what is
        left in the process group. Returns the pids that had to be killed."""
        pgid = self.proc.pid  # setsid made it the leader of its own group
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                pass
        deadline = time.monotonic() + 10
        while _group_pids(pgid) and time.monotonic() < deadline:
            time.sleep(0.3)
        killed = _group_pids(pgid)
        if killed:
            try:
                os.killpg(pgid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if self.proc.poll() is None:
            self.proc.wait(timeout=10)
        return killed


@contextmanager
def dagster_dev(workdir: Path, specs: Path, *, startup_timeout: float = 180,
                extra_env: dict[str, str] | None = None) -> Iterator[DagsterDev]:
    """Start `dagster dev` on a free port with DAGSTER_HOME=workdir/dagster_home; stop it on exit."""
    home, runs = workdir / "dagster_home", workdir / "runs"
    home.mkdir(parents=True, exist_ok=True)
    runs.mkdir(parents=True, exist_ok=True)
    shutil.copy(SQLITE_INSTANCE, home / "dagster.yaml")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("DAGSTER_", "YOTO_"))}
    env.update({"DAGSTER_HOME": str(home), "YOTO_TASK_SPECS": str(specs), "YOTO_RUNS": str(runs),
                "MUJOCO_GL": env.get("MUJOCO_GL", "egl"), "PYOPENGL_PLATFORM": env.get("PYOPENGL_PLATFORM", "egl"),
                "PYTHONUNBUFFERED": "1", **(extra_env or {})})
    dagster = Path(sys.executable).with_name("dagster")
    t0 = time.monotonic()
    for attempt in range(3):  # the free port can be taken by another process before the webserver binds it
        port = free_port()
        log_path = workdir / ("dagster_dev.log" if attempt == 0 else f"dagster_dev.{attempt}.log")
        with open(log_path, "wb") as log:
            proc = subprocess.Popen([str(dagster), "dev", "-w", str(WORKSPACE), "-h", "127.0.0.1", "-p", str(port)],
                                    cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, preexec_fn=_restore_signals)
        server = DagsterDev(f"http://127.0.0.1:{port}", home, specs, runs, log_path, proc)
        try:
            server.wait_loaded(startup_timeout)
            break
        except AssertionError:
            server.stop()
            if attempt == 2 or BIND_ERROR not in server.log_tail(400).lower():
                raise
    server.timings["startup_s"] = round(time.monotonic() - t0, 1)
    try:
        yield server
    finally:
        t1 = time.monotonic()
        killed = server.stop()
        server.timings["shutdown_s"] = round(time.monotonic() - t1, 1)
        # Shown by pytest only for a failing test: what the server said.
        print(f"----- dagster dev log {server.log_path} (last lines) -----\n{server.log_tail(200)}")
        print(f"dagster dev timings: {server.timings}; killed after SIGTERM: {killed or 'none'}")


# --------------------------------------------------------------------------- GraphQL documents

LOCATION_QUERY = """
query Location { workspaceOrError { __typename ... on Workspace { locationEntries {
  name loadStatus
  locationOrLoadError { __typename
    ... on RepositoryLocation { name repositories { name } }
    ... on PythonError { message stack } } } } } }
"""

RELOAD_MUTATION = """
mutation Reload($name: String!) { reloadRepositoryLocation(repositoryLocationName: $name) { __typename
  ... on WorkspaceLocationEntry { name loadStatus }
  ... on ReloadNotSupported { message }
  ... on RepositoryLocationNotFound { message }
  ... on UnauthorizedError { message }
  ... on PythonError { message stack } } }
"""

ASSET_NODES_QUERY = """
query Assets($group: AssetGroupSelector) { assetNodes(group: $group) {
  assetKey { path } groupName description opNames jobNames
  metadataEntries { __typename label description
    ... on PathMetadataEntry { path }
    ... on MarkdownMetadataEntry { mdStr }
    ... on TextMetadataEntry { text } } } }
"""

LAUNCH_MUTATION = """
mutation Launch($executionParams: ExecutionParams!) { launchRun(executionParams: $executionParams) {
  __typename
  ... on LaunchRunSuccess { run { runId status } }
  ... on RunConfigValidationInvalid { errors { message reason } }
  ... on InvalidStepError { invalidStepKey }
  ... on InvalidSubsetError { message }
  ... on PipelineNotFoundError { message }
  ... on RunConflict { message }
  ... on UnauthorizedError { message }
  ... on PythonError { message stack } } }
"""

RUN_QUERY = """
query Run($runId: ID!) { runOrError(runId: $runId) { __typename
  ... on Run { runId status }
  ... on RunNotFoundError { message }
  ... on PythonError { message } } }
"""

RUN_EVENTS_QUERY = """
query RunEvents($runId: ID!) { logsForRun(runId: $runId) { __typename
  ... on EventConnection { events { __typename
    ... on MessageEvent { message level }
    ... on ExecutionStepFailureEvent { error { message } }
    ... on RunFailureEvent { error { message } } } }
  ... on PythonError { message } } }
"""

RUNS_QUERY = """
query Runs { runsOrError { __typename ... on Runs { results { runId status } } ... on PythonError { message } } }
"""

LATEST_MATERIALIZATION_QUERY = """
query Latest($key: AssetKeyInput!) { assetNodeOrError(assetKey: $key) { __typename
  ... on AssetNode { assetMaterializations(limit: 1) { runId timestamp
    metadataEntries { __typename label ... on TextMetadataEntry { text } ... on PathMetadataEntry { path } } } }
  ... on AssetNotFoundError { message } } }
"""
