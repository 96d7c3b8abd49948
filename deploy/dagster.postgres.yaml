# Instance for a shared deployment: run, event-log and schedule storage in PostgreSQL, so that several
# processes (webserver, daemon, run workers, possibly on several machines) see one history. Copy it to
# $DAGSTER_HOME/dagster.yaml and set, for every Dagster process:
#   DAGSTER_PG_HOST      server host name or address (e.g. 127.0.0.1, db.internal)
#   DAGSTER_PG_PORT      server port (5432 by default on a PostgreSQL install)
#   DAGSTER_PG_USERNAME  role that owns the database (it creates Dagster's tables on first use)
#   DAGSTER_PG_PASSWORD  its password
#   DAGSTER_PG_DB        database name (create it first: createdb -O <role> <db>)
# Needs the pip package dagster-postgres (a dependency in pyproject.toml). Tested against a real server
# by tests/test_postgres_storage.py.
storage:
  postgres:
    postgres_db:
      hostname:
        env: DAGSTER_PG_HOST
      port:
        env: DAGSTER_PG_PORT
      username:
        env: DAGSTER_PG_USERNAME
      password:
        env: DAGSTER_PG_PASSWORD
      db_name:
        env: DAGSTER_PG_DB
      # SQLAlchemy 2.1 maps a bare postgresql:// to psycopg 3; dagster-postgres ships psycopg2.
      scheme: postgresql+psycopg2
telemetry:
  enabled: false
# Simulation, rendering and training are CPU-bound: one run at a time on a small machine, as in
# deploy/dagster.sqlite.yaml; raise it to the number of runs the machine can hold.
concurrency:
  runs:
    max_concurrent_runs: 1
