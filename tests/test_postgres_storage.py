"""Dagster storage beyond one machine: deploy/dagster.postgres.yaml against a real PostgreSQL server, and
deploy/dagster.k8s.yaml validated against dagster's and dagster-k8s's config schemas (no cluster needed).

The server test initdb's a throwaway cluster in a temp dir with the Debian package's binaries
(/usr/lib/postgresql/*/bin, installed by scripts/install_system_deps.sh), starts it on a free port on
127.0.0.1 with its unix socket in the temp dir, creates a role and a database over the socket, points a
DagsterInstance at it through the DAGSTER_PG_* variables, materializes pick_box/task_spec and reads the
materialization back from the server's tables. It is skipped only when the binaries are absent.
"""
from __future__ import annotations

import importlib
import json
import os
import pwd
import secrets
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from glob import glob
from pathlib import Path
from typing import Iterator

import dagster as dg
import pytest
import yaml
from dagster._config import process_config
from dagster._core.errors import DagsterInvalidConfigError
from dagster._core.instance.config import dagster_instance_config
from dagster._core.storage.config import pg_config

from assets_defs.factory import build_definitions
from dagster_server import REPO, free_port, make_specs_folder

PG_YAML = REPO / "deploy" / "dagster.postgres.yaml"
K8S_YAML = REPO / "deploy" / "dagster.k8s.yaml"
PG_ENV = ("DAGSTER_PG_HOST", "DAGSTER_PG_PORT", "DAGSTER_PG_USERNAME", "DAGSTER_PG_PASSWORD", "DAGSTER_PG_DB")
TASK_SPEC = dg.AssetKey(["pick_box", "task_spec"])


def _pg_bin() -> Path | None:
    """The newest PostgreSQL server bin dir (Debian: /usr/lib/postgresql/<major>/bin), else initdb on PATH."""
    found = sorted(glob("/usr/lib/postgresql/*/bin/pg_ctl"), key=lambda p: int(Path(p).parts[-3]))
    if found:
        return Path(found[-1]).parent
    on_path = shutil.which("initdb")
    return Path(on_path).parent if on_path and shutil.which("pg_ctl") else None


# --------------------------------------------------------------------------- a throwaway server

@dataclass(frozen=True)
class PgServer:
    bin: Path
    root: Path
    port: int
    user: str
    password: str
    db: str
    admin: str
    os_user: str | None  # the unprivileged account the server runs as when the tests run as root

    @property
    def socket_dir(self) -> Path:
        return self.root / "sock"

    def env(self) -> dict[str, str]:
        """deploy/dagster.postgres.yaml's variables: TCP on 127.0.0.1 with a password, as a remote server."""
        return {"DAGSTER_PG_HOST": "127.0.0.1", "DAGSTER_PG_PORT": str(self.port), "DAGSTER_PG_USERNAME": self.user,
                "DAGSTER_PG_PASSWORD": self.password, "DAGSTER_PG_DB": self.db}

    def connect(self, admin: bool = False):
        import psycopg2  # a dependency of dagster-postgres

        if admin:  # the superuser over the unix socket (trust), as a DBA on the database host
            return psycopg2.connect(host=str(self.socket_dir), port=self.port, user=self.admin, dbname="postgres")
        return psycopg2.connect(host="127.0.0.1", port=self.port, user=self.user, password=self.password,
                                dbname=self.db)


def _run(server_bin: Path, args: list[str], os_user: str | None, log: Path | None = None,
         timeout: float = 90) -> None:
    cmd = [str(server_bin / args[0]), *args[1:]]
    kwargs = {"user": os_user, "group": pwd.getpwnam(os_user).pw_gid, "extra_groups": []} if os_user else {}
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL, **kwargs)
    if done.returncode != 0:
        server_log = log.read_text(errors="replace")[-4000:] if log and log.exists() else "(no server log)"
        raise AssertionError(f"{' '.join(cmd)} exited {done.returncode}\nstdout: {done.stdout[-2000:]}\n"
                             f"stderr: {done.stderr[-2000:]}\nserver log:\n{server_log}")


@pytest.fixture
def postgres() -> Iterator[PgServer]:
    server_bin = _pg_bin()
    if server_bin is None:
        pytest.skip("PostgreSQL server binaries not found (no /usr/lib/postgresql/*/bin/pg_ctl, no initdb on "
                    "PATH): run `make setup`, whose scripts/install_system_deps.sh installs the Debian package "
                    "postgresql")
    os_user = None
    if os.geteuid() == 0:  # initdb and postgres refuse to run as root
        try:
            os_user = pwd.getpwnam("postgres").pw_name
        except KeyError:
            raise AssertionError("running as root and there is no 'postgres' account to run the server as; "
                                 "the Debian package postgresql creates it") from None
    # Not under pytest's tmp_path: its parent is private to the test user, and the server's account must
    # reach the data dir and the socket; a short path also keeps the socket under the 107-byte limit.
    root = Path(tempfile.mkdtemp(prefix="yoto-pg-"))
    if os_user:
        os.chown(root, pwd.getpwnam(os_user).pw_uid, pwd.getpwnam(os_user).pw_gid)
    (root / "sock").mkdir()
    if os_user:
        os.chown(root / "sock", pwd.getpwnam(os_user).pw_uid, pwd.getpwnam(os_user).pw_gid)
    data, log = root / "data", root / "server.log"
    server = None
    try:
        _run(server_bin, ["initdb", "-D", str(data), "-U", "yoto_admin", "--auth-local=trust",
                          "--auth-host=scram-sha-256", "-E", "UTF8", "--no-locale", "--no-sync"], os_user)
        for attempt in range(3):  # another process may take the free port between probe and bind
            port = free_port()
            options = (f"-p {port} -k {root / 'sock'} -c listen_addresses=127.0.0.1 "
                       "-c fsync=off -c synchronous_commit=off -c full_page_writes=off")
            try:
                _run(server_bin, ["pg_ctl", "-D", str(data), "-l", str(log), "-o", options, "-w", "-t", "60",
                                  "start"], os_user, log)
                break
            except AssertionError:
                if attempt == 2 or "could not bind" not in log.read_text(errors="replace"):
                    raise
        server = PgServer(server_bin, root, port, "yoto_dagster", secrets.token_hex(12), "yoto_dagster",
                          "yoto_admin", os_user)
        conn = server.connect(admin=True)
        conn.autocommit = True
        with conn.cursor() as cur:
            cur.execute(f"CREATE ROLE {server.user} LOGIN PASSWORD %s", (server.password,))
            cur.execute(f"CREATE DATABASE {server.db} OWNER {server.user}")
        conn.close()
        yield server
    finally:
        if (data / "postmaster.pid").exists():
            try:
                _run(server_bin, ["pg_ctl", "-D", str(data), "-m", "fast", "-w", "-t", "30", "stop"], os_user, log)
            finally:
                print(f"----- postgres server log -----\n{log.read_text(errors='replace')[-3000:] if log.exists() else ''}")
        shutil.rmtree(root, ignore_errors=True)


# --------------------------------------------------------------------------- the server test

@pytest.mark.slow
def test_materialization_is_stored_in_postgres(postgres, tmp_path, monkeypatch):
    from dagster_postgres import PostgresEventLogStorage, PostgresRunStorage, PostgresScheduleStorage

    home, runs = tmp_path / "dagster_home", tmp_path / "runs"
    home.mkdir()
    shutil.copy(PG_YAML, home / "dagster.yaml")
    monkeypatch.setenv("DAGSTER_HOME", str(home))
    monkeypatch.setenv("YOTO_RUNS", str(runs))
    for key, value in postgres.env().items():
        monkeypatch.setenv(key, value)
    defs = build_definitions(make_specs_folder(tmp_path / "task_specs", fixture_tasks=("pick_box",)))

    t0 = time.monotonic()
    with dg.DagsterInstance.get() as instance:
        assert isinstance(instance.run_storage, PostgresRunStorage), type(instance.run_storage)
        assert isinstance(instance.event_log_storage, PostgresEventLogStorage), type(instance.event_log_storage)
        assert isinstance(instance.schedule_storage, PostgresScheduleStorage), type(instance.schedule_storage)
        result = dg.materialize(list(defs.assets), resources=defs.resources, instance=instance, selection=[TASK_SPEC])
        assert result.success
        run_id = result.run_id
    elapsed = time.monotonic() - t0

    # A new instance (new connection pool, nothing cached) reads the run back from the server.
    spec_hash = json.loads((runs / "pick_box" / "task_spec" / "spec.json").read_text())["spec_hash"]
    with dg.DagsterInstance.get() as again:
        event = again.get_latest_materialization_event(TASK_SPEC)
        assert event is not None and event.run_id == run_id
        assert event.asset_materialization.metadata["spec_hash"].value == spec_hash
        assert again.get_run_by_id(run_id).status == dg.DagsterRunStatus.SUCCESS

    # ... and it is in the database's own tables, written by the application role over TCP.
    conn = postgres.connect()
    try:
        with conn.cursor() as cur:
            cur.execute("SELECT run_id, asset_key FROM event_logs WHERE dagster_event_type = 'ASSET_MATERIALIZATION'")
            assert cur.fetchall() == [(run_id, TASK_SPEC.to_string())]
            cur.execute("SELECT status FROM runs WHERE run_id = %s", (run_id,))
            assert cur.fetchall() == [("SUCCESS",)]
            cur.execute("SELECT count(*) FROM event_logs WHERE run_id = %s", (run_id,))
            assert cur.fetchone()[0] >= 5  # run start, step start, output, materialization, step and run success
    finally:
        conn.close()
    assert not [p for p in home.rglob("*.db")], "the instance fell back to sqlite files in DAGSTER_HOME"
    print(f"materialize against postgres: {elapsed:.1f} s")


# --------------------------------------------------------------------------- config validation (no server)

def _instance_config(tmp_path: Path, source: Path, text: str | None = None) -> dict:
    home = tmp_path / "home"
    home.mkdir(exist_ok=True)
    (home / "dagster.yaml").write_text(text if text is not None else source.read_text())
    config, custom_class = dagster_instance_config(str(home))
    assert custom_class is None
    return dict(config)


def _pg_env(monkeypatch) -> dict[str, str]:
    env = {"DAGSTER_PG_HOST": "db.internal", "DAGSTER_PG_PORT": "5433", "DAGSTER_PG_USERNAME": "yoto",
           "DAGSTER_PG_PASSWORD": "s3cret", "DAGSTER_PG_DB": "dagster"}
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    return env


def test_postgres_instance_config_resolves_every_setting_from_the_environment(tmp_path, monkeypatch):
    from dagster_postgres.utils import pg_url_from_config

    _pg_env(monkeypatch)
    config = _instance_config(tmp_path, PG_YAML)
    storage = config["storage"]["postgres"]
    referenced = {v["env"] for v in storage["postgres_db"].values() if isinstance(v, dict) and "env" in v}
    assert referenced == set(PG_ENV)
    resolved = process_config(pg_config(), storage)
    assert resolved.success, resolved.errors
    assert pg_url_from_config(resolved.value) == "postgresql+psycopg2://yoto:s3cret@db.internal:5433/dagster"
    assert config["concurrency"]["runs"]["max_concurrent_runs"] == 1

    monkeypatch.delenv("DAGSTER_PG_HOST")
    missing = process_config(pg_config(), storage)
    assert not missing.success
    assert "DAGSTER_PG_HOST" in " ".join(e.message for e in missing.errors)


def test_k8s_instance_config_validates(tmp_path, monkeypatch):
    dagster_k8s = pytest.importorskip(
        "dagster_k8s", reason="dagster-k8s is not installed (pip install '.[scale]' or '.[test]')")
    _pg_env(monkeypatch)
    k8s_env = {"DAGSTER_K8S_NAMESPACE": "yoto", "DAGSTER_K8S_INSTANCE_CONFIG_MAP": "yoto-dagster-instance",
               "DAGSTER_K8S_PG_SECRET": "yoto-postgres", "DAGSTER_K8S_SERVICE_ACCOUNT": "yoto-runner",
               "YOTO_IMAGE": "registry.example/yoto-pipeline:abc123"}
    for key, value in k8s_env.items():
        monkeypatch.setenv(key, value)

    config = _instance_config(tmp_path, K8S_YAML)
    assert process_config(pg_config(), config["storage"]["postgres"]).success
    launcher = config["run_launcher"]
    assert (launcher["module"], launcher["class"]) == ("dagster_k8s", "K8sRunLauncher")
    launcher_class = getattr(importlib.import_module(launcher["module"]), launcher["class"])
    assert launcher_class is dagster_k8s.K8sRunLauncher
    resolved = process_config(launcher_class.config_type(), launcher["config"])
    assert resolved.success, [e.message for e in resolved.errors]
    value = resolved.value
    assert value["job_namespace"] == "yoto" and value["job_image"] == k8s_env["YOTO_IMAGE"]
    assert value["instance_config_map"] == "yoto-dagster-instance"
    assert value["postgres_password_secret"] == "yoto-postgres"
    runs_env = next(v for v in value["env_vars"] if v.startswith("YOTO_RUNS="))
    mounts = {m["mountPath"] for m in value["volume_mounts"]}
    assert runs_env.split("=", 1)[1] in mounts, "YOTO_RUNS must point at the shared volume"
    claims = {v["persistentVolumeClaim"]["claimName"] for v in value["volumes"]}
    assert claims == {"yoto-runs"}

    # the same check rejects what a cluster would: a missing variable, a misspelt key
    monkeypatch.delenv("DAGSTER_K8S_NAMESPACE")
    missing = process_config(launcher_class.config_type(), launcher["config"])
    assert not missing.success and "DAGSTER_K8S_NAMESPACE" in " ".join(e.message for e in missing.errors)
    monkeypatch.setenv("DAGSTER_K8S_NAMESPACE", "yoto")
    typo = dict(launcher["config"], job_namespce="yoto")
    wrong = process_config(launcher_class.config_type(), typo)
    assert not wrong.success and "job_namespce" in " ".join(e.message for e in wrong.errors)
    bad_monitoring = yaml.safe_load(K8S_YAML.read_text())
    bad_monitoring["run_monitoring"]["start_timeout_second"] = 600
    with pytest.raises(DagsterInvalidConfigError, match="start_timeout_second"):
        _instance_config(tmp_path, K8S_YAML, yaml.safe_dump(bad_monitoring))
