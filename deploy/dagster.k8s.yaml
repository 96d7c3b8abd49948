# Instance for a Kubernetes cluster (README "Scaling out"): every run is its own Kubernetes Job, the
# history lives in PostgreSQL, run outputs on a volume that every run pod mounts. Deploy the webserver,
# the daemon and the code location with Dagster's Helm chart (or your own manifests) using an image
# built from this repository (`pip install '.[scale]'`), and put this file into the ConfigMap named by
# DAGSTER_K8S_INSTANCE_CONFIG_MAP (mounted as $DAGSTER_HOME/dagster.yaml in every Dagster pod).
#
# Environment of the webserver and daemon pods:
#   DAGSTER_PG_HOST, DAGSTER_PG_PORT, DAGSTER_PG_USERNAME, DAGSTER_PG_PASSWORD, DAGSTER_PG_DB
#                                    as in deploy/dagster.postgres.yaml (the password from a Secret)
#   DAGSTER_K8S_NAMESPACE            namespace the run Jobs are created in
#   DAGSTER_K8S_INSTANCE_CONFIG_MAP  ConfigMap holding this file
#   DAGSTER_K8S_PG_SECRET            Secret with the key postgresql-password for the run pods
#   DAGSTER_K8S_SERVICE_ACCOUNT      service account of the run pods (may create Jobs for steps)
#   YOTO_IMAGE                       the image of the code location (tag it by git commit)
#   YOTO_DATASETS_URL                where the training datasets are published (s3://bucket/prefix; empty:
#                                    they stay on the volume); checkpoint runs read them from there
# Object-store credentials: an IAM role on the run pods' service account, or a Secret with AWS_ACCESS_KEY_ID,
# AWS_SECRET_ACCESS_KEY (and FSSPEC_S3_ENDPOINT_URL for MinIO or Ceph) named under env_secrets below.
# and a PersistentVolumeClaim named yoto-runs (ReadWriteMany: NFS, EFS, Filestore, CephFS) that holds the
# run outputs, mounted at /data/runs in every run pod (YOTO_RUNS=/data/runs).
# Validated (without a cluster) by tests/test_postgres_storage.py::test_k8s_instance_config_validates.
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
run_launcher:
  module: dagster_k8s
  class: K8sRunLauncher
  config:
    load_incluster_config: true
    job_namespace:
      env: DAGSTER_K8S_NAMESPACE
    instance_config_map:
      env: DAGSTER_K8S_INSTANCE_CONFIG_MAP
    postgres_password_secret:
      env: DAGSTER_K8S_PG_SECRET
    service_account_name:
      env: DAGSTER_K8S_SERVICE_ACCOUNT
    job_image:
      env: YOTO_IMAGE
    image_pull_policy: IfNotPresent
    # The run pods get the database settings from the launching process (names only: values are
    # read there) and write their outputs to the shared volume.
    env_vars:
      - DAGSTER_PG_HOST
      - DAGSTER_PG_PORT
      - DAGSTER_PG_USERNAME
      - DAGSTER_PG_DB
      - YOTO_RUNS=/data/runs
      - YOTO_DATASETS_URL
      - MUJOCO_GL=egl
    # env_secrets: [yoto-object-store]   # the credentials Secret, when no IAM role provides them
    volumes:
      - name: yoto-runs
        persistentVolumeClaim:
          claimName: yoto-runs
    volume_mounts:
      - name: yoto-runs
        mountPath: /data/runs
    # One run = simulation, rendering or training on CPU: give it whole cores; a training run may ask for
    # a GPU node through run tags (dagster-k8s/config) on the job instead.
    resources:
      requests:
        cpu: "2"
        memory: 8Gi
      limits:
        memory: 16Gi
    fail_pod_on_run_failure: true
# A run pod that dies (node lost, OOM) is marked failed instead of hanging in STARTED.
run_monitoring:
  enabled: true
  start_timeout_seconds: 600
  max_resume_run_attempts: 0
telemetry:
  enabled: false
concurrency:
  runs:
    max_concurrent_runs: 8
