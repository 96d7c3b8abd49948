# Persistent local instance for `make demo` and `make ui`: run, event-log and schedule storage in
# sqlite under DAGSTER_HOME (the default storage when none is configured).
telemetry:
  enabled: false
# Simulation, rendering and training are CPU-bound: one run at a time on a small machine; raise this
# on a bigger one. Runs launched from the UI wait in the queue.
concurrency:
  runs:
    max_concurrent_runs: 1
  # the "simulation" (raw_video, injected_motion, rollouts) and "training" (checkpoint) pools: one
  # op of each pool at a time across all runs, so two rollouts never share the 2 cores
  pools:
    default_limit: 1
# No "join the community" dialog over the UI of a fresh local instance.
nux:
  enabled: false
