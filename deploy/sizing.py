#!/usr/bin/env python3
"""Shared-memory sizing of a Tessera pipeline, and a check of the deploy files against it.

    python3 deploy/sizing.py size deploy/tessera.toml --workers 2   # what /dev/shm must hold
    python3 deploy/sizing.py check deploy                           # compose + Kubernetes vs tessera.toml

The formula (deploy/README.md, "Sizing shared memory"): every running worker's publisher
preallocates one iceoryx2 data segment of

    slots = max_subscribers * (subscriber_buffer + max_in_flight) + 2      (2: loaned samples)

samples. Only the pages a sample's bytes touch are allocated (tmpfs is sparse), so what counts
against a tmpfs `size=`, a Kubernetes `sizeLimit` and a memory cgroup is at most

    per_worker = slots * (max_slice_len + 2 pages)      (iceoryx2's sample headers, page rounding)

and the services' own management files add SERVICE_OVERHEAD. `ls -l /dev/shm` shows far more
(64 x max_slice_len per slot): iceoryx2 pads every element of the `[u8]` payload to the 64-byte
payload alignment, and those pages are never touched.

`check` needs PyYAML (python/requirements-test.txt). Exit 0 when every check passes, 1 with every
failure listed.
"""

import argparse
import math
import sys
import tomllib
from pathlib import Path

PAGE = 4096
MIB = 1 << 20
# The prediction, event and connected services' management segments and each port's connection
# files: 12 KiB measured with one aggregator and two workers; 1 MiB leaves room for 16 workers.
SERVICE_OVERHEAD = 1 * MIB
# iceoryx2 slots per publisher beyond the subscribers' buffers: the publisher's loaned samples.
LOANED_SAMPLES = 2
# Where iceoryx2 0.10 keeps its node and service files (its default root; Tessera does not change it).
ICEORYX2_ROOT = "/tmp/iceoryx2"
SHM = "/dev/shm"


def transport(toml_path):
    """The [transport] of a tessera.toml, with the defaults of the keys it leaves out."""
    defaults = {"max_publishers": 16, "max_subscribers": 1, "subscriber_buffer": 8,
                "max_in_flight": 8, "max_slice_len": 1 << 20}
    with open(toml_path, "rb") as f:
        section = tomllib.load(f).get("transport", {})
    return {**defaults, **{k: v for k, v in section.items() if k in defaults}}


def slots(t):
    return t["max_subscribers"] * (t["subscriber_buffer"] + t["max_in_flight"]) + LOANED_SAMPLES


def per_worker_bytes(t):
    """Upper bound of the /dev/shm bytes one worker's publisher allocates."""
    slot = math.ceil(t["max_slice_len"] / PAGE) * PAGE + 2 * PAGE
    return slots(t) * slot


def shm_bytes(t, workers):
    """What /dev/shm must hold for `workers` workers (at most max_publishers can connect)."""
    if workers > t["max_publishers"]:
        raise ValueError(f"{workers} workers, but [transport] max_publishers = {t['max_publishers']}")
    return workers * per_worker_bytes(t) + SERVICE_OVERHEAD


def quantity(text):
    """A Kubernetes quantity ("64Mi", "2Gi", "500M") or a compose byte size ("320m") in bytes."""
    s = str(text).strip()
    units = {"Ki": 1 << 10, "Mi": 1 << 20, "Gi": 1 << 30, "Ti": 1 << 40,
             "k": 1000, "K": 1000, "M": 10**6, "G": 10**9, "T": 10**12}
    for suffix, factor in sorted(units.items(), key=lambda u: -len(u[0])):
        if s.endswith(suffix):
            return int(float(s[: -len(suffix)]) * factor)
    # compose (docker's RAMInBytes): b, k, m, g with binary multiples, case-insensitive.
    compose = {"b": 1, "kb": 1 << 10, "k": 1 << 10, "mb": 1 << 20, "m": 1 << 20, "gb": 1 << 30, "g": 1 << 30}
    for suffix, factor in sorted(compose.items(), key=lambda u: -len(u[0])):
        if s.lower().endswith(suffix):
            return int(float(s[: -len(suffix)]) * factor)
    return int(s)


def seconds(text):
    """A compose duration ("120s", "2m") or a number of seconds."""
    s = str(text)
    for suffix, factor in (("ms", 0.001), ("s", 1), ("m", 60), ("h", 3600)):
        if s.endswith(suffix) and s[: -len(suffix)].replace(".", "", 1).isdigit():
            return float(s[: -len(suffix)]) * factor
    return float(s)


class Checks:
    def __init__(self):
        self.failures = []

    def expect(self, ok, what):
        print(("ok    " if ok else "FAIL  ") + what)
        if not ok:
            self.failures.append(what)


def runs_worker(argv):
    return bool(argv) and argv[0] == "worker"


def check_compose(c, deploy, t):
    import yaml

    services = yaml.safe_load((deploy / "compose.yaml").read_text())["services"]
    agg = services["aggregator"]
    workers = [n for n, s in services.items() if runs_worker(s.get("command"))]
    need = shm_bytes(t, t["max_publishers"])
    c.expect(agg.get("ipc") == "shareable", "compose: the aggregator's IPC namespace is shareable")
    have = quantity(agg.get("shm_size", "64m"))
    c.expect(have >= need, f"compose: shm_size {agg.get('shm_size')} = {have} B holds max_publishers = "
             f"{t['max_publishers']} workers ({need} B)")
    c.expect(bool(workers), "compose: at least one worker service")
    for name in workers:
        c.expect(services[name].get("ipc") == "service:aggregator",
                 f"compose: {name} joins the aggregator's IPC namespace and /dev/shm")
    users = {s.get("user") for s in services.values()}
    c.expect(len(users) == 1 and None not in users, f"compose: every service runs as one user ({users})")
    for name, s in services.items():
        mounts = [v.split(":")[:2] for v in s.get("volumes", []) if isinstance(v, str)]
        c.expect(["iceoryx2-root", ICEORYX2_ROOT] in mounts,
                 f"compose: {name} mounts the shared iceoryx2 root at {ICEORYX2_ROOT}")
    return seconds(agg.get("stop_grace_period", "10s"))


def check_kubernetes(c, deploy, t):
    import yaml

    docs = [d for p in sorted((deploy / "kubernetes").glob("*.yaml"))
            for d in yaml.safe_load_all(p.read_text()) if d]
    by_kind = {}
    for d in docs:
        by_kind.setdefault(d["kind"], []).append(d)
    (dep,) = by_kind["Deployment"]
    pod = dep["spec"]["template"]["spec"]
    volumes = {v["name"]: v for v in pod["volumes"]}
    sidecars = [k for k in pod.get("initContainers", []) if k.get("restartPolicy") == "Always"]
    containers = sidecars + pod["containers"]
    workers = [k for k in containers if runs_worker(k.get("args"))]
    need = shm_bytes(t, len(workers))
    shm_volumes = {}
    for k in containers:
        mounts = {m["mountPath"]: m["name"] for m in k.get("volumeMounts", [])}
        for path in (SHM, ICEORYX2_ROOT):
            c.expect(path in mounts, f"kubernetes: container {k['name']} mounts {path}")
            shm_volumes.setdefault(path, set()).add(mounts.get(path))
    for path, names in shm_volumes.items():
        c.expect(len(names) == 1, f"kubernetes: every container mounts the same volume at {path}")
        (name,) = names if len(names) == 1 else (None,)
        empty = volumes.get(name, {}).get("emptyDir", {})
        c.expect(empty.get("medium") == "Memory", f"kubernetes: {path} is a memory-backed emptyDir")
        if path == SHM:
            have = quantity(empty.get("sizeLimit", "0"))
            c.expect(have >= need, f"kubernetes: /dev/shm sizeLimit {empty.get('sizeLimit')} = {have} B holds "
                     f"{len(workers)} workers ({need} B)")
    for k in workers:
        limit = quantity(k.get("resources", {}).get("limits", {}).get("memory", "0"))
        c.expect(limit >= per_worker_bytes(t) + 64 * MIB,
                 f"kubernetes: worker {k['name']}'s memory limit holds its segment "
                 f"({per_worker_bytes(t)} B) and 64 MiB of its own")
    for k in containers:
        for probe, path in (("livenessProbe", "/healthz"), ("readinessProbe", "/readyz")):
            got = k.get(probe, {}).get("httpGet", {}).get("path")
            c.expect(got == path, f"kubernetes: {k['name']} {probe} asks {path}")
    sc = pod.get("securityContext", {})
    c.expect(sc.get("runAsNonRoot") and "runAsUser" in sc and not any(
        "runAsUser" in k.get("securityContext", {}) for k in containers),
        "kubernetes: one non-root user for every container of the pod")
    c.expect(not pod.get("hostIPC"), "kubernetes: no hostIPC")
    (cm,) = by_kind["ConfigMap"]
    c.expect(cm["data"]["tessera.toml"] == (deploy / "tessera.toml").read_text(),
             "kubernetes: the ConfigMap's tessera.toml is deploy/tessera.toml verbatim")
    (pvc,) = by_kind["PersistentVolumeClaim"]
    (cron,) = by_kind["CronJob"]
    cron_pod = cron["spec"]["jobTemplate"]["spec"]["template"]["spec"]
    for what, spec in (("the pipeline", pod), ("the selection job", cron_pod)):
        claims = {v["persistentVolumeClaim"]["claimName"] for v in spec["volumes"] if "persistentVolumeClaim" in v}
        c.expect(claims == {pvc["metadata"]["name"]}, f"kubernetes: {what} mounts the dataset claim")
    return pod["terminationGracePeriodSeconds"]


def check(deploy):
    deploy = Path(deploy)
    t = transport(deploy / "tessera.toml")
    c = Checks()
    compose_grace = check_compose(c, deploy, t)
    kube_grace = check_kubernetes(c, deploy, t)
    c.expect(kube_grace >= compose_grace, f"kubernetes: grace period {kube_grace} s >= the aggregator's "
             f"drain allowance {compose_grace} s")
    if c.failures:
        print(f"{len(c.failures)} checks failed", file=sys.stderr)
        for f in c.failures:
            print(f"  {f}", file=sys.stderr)
        return 1
    return 0


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    size = sub.add_parser("size", help="what /dev/shm must hold for a tessera.toml")
    size.add_argument("toml")
    size.add_argument("--workers", type=int, help="running workers (default: max_publishers)")
    chk = sub.add_parser("check", help="check compose.yaml and kubernetes/ against tessera.toml")
    chk.add_argument("deploy_dir")
    args = parser.parse_args()
    if args.command == "check":
        return check(args.deploy_dir)
    t = transport(args.toml)
    workers = args.workers if args.workers is not None else t["max_publishers"]
    total = shm_bytes(t, workers)
    print(f"slots per worker:      {slots(t)}")
    print(f"per worker:            {per_worker_bytes(t)} B ({per_worker_bytes(t) / MIB:.1f} MiB)")
    print(f"/dev/shm, {workers} workers: {total} B ({total / MIB:.1f} MiB)")
    print(f"apparent (ls -l) per worker: {slots(t) * 64 * t['max_slice_len'] / MIB:.0f} MiB, never touched")
    return 0


if __name__ == "__main__":
    sys.exit(main())
