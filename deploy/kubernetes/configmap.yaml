# tessera.toml for every container of the pipeline and the selection job: deploy/tessera.toml,
# verbatim (a test checks that they are equal). Regenerate with
#   kubectl create configmap tessera-config --from-file=deploy/tessera.toml --dry-run=client -o yaml
apiVersion: v1
kind: ConfigMap
metadata:
  name: tessera-config
  labels:
    app.kubernetes.io/name: tessera
data:
  tessera.toml: |
    # tessera.toml for a deployed pipeline: /etc/tessera/tessera.toml under systemd, the ConfigMap
    # `tessera-config` in Kubernetes (kubernetes/configmap.yaml holds this file verbatim; a test
    # checks), /etc/tessera/tessera.toml in the container image's compose example.
    # Every key: docs/config.md; `tessera config check tessera.toml` validates the file;
    # `tessera config default` prints every default. Environment overrides: TESSERA_<SECTION>__<KEY>.
    #
    # The aggregator and every worker of one pipeline must read the same [transport]: iceoryx2 lets
    # the first process create the services and refuses later ones with other options.

    [transport]
    service = "tessera"
    # The shared-memory size follows from these four (deploy/README.md, "Sizing shared memory"):
    # each running worker preallocates
    #   (max_subscribers x (subscriber_buffer + max_in_flight) + 2) x max_slice_len
    # = (1 x (8 + 8) + 2) x 1 MiB = 18 MiB (18.1 MiB with iceoryx2's headers and page rounding).
    max_publishers = 16
    max_subscribers = 1
    subscriber_buffer = 8
    max_in_flight = 8
    max_slice_len = 1048576
    overflow = "backpressure"
    publish_timeout_ms = 30000
    tick_ms = 500

    [aggregate]
    out = "/var/lib/tessera/dataset"
    roll_scenes = 2048
    roll_secs = 30.0
    max_pending = 8192

    [grid]
    rows = 20
    cols = 20

    [cost]
    per_actor = 1.0
    per_region = 0.0
    per_scene = 0.0
    min_cost = 1.0

    [cost.class_weights]
    vehicle = 1.0
    pedestrian = 1.0
    cyclist = 1.0

    [select]
    strategy = "fine"
    min_actors = 5
    seed = 0
    reserve_quantile = 0.9
