# Persistent local instance: run, event-log and schedule storage in sqlite under DAGSTER_HOME.
telemetry:
  enabled: false
