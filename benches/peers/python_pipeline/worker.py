"""Python peer of `tessera worker replay`: send the prediction logs of a directory over a Unix socket.

Reads every `*.tpl` log of DIR in file-name order (the prediction-log format of
`schemas/prediction-message.json`, `log_file`) and sends each record's message to the
aggregator's Unix domain socket, framed as

    u64 little-endian length L (= 192 + payload_len) | 192-byte header | payload (L - 192 bytes)

Like Tessera's publisher, the worker stamps its own `worker_id` (header offset 8) and a
per-worker `sequence` counting from 0 (offset 16) into each header; every other byte is sent as
it is in the log. The log is memory-mapped and each payload goes to `sendall` as a memoryview
of the mapping: no copy in Python, one copy into the socket by the kernel.

Imports only the standard library (no numpy) so that the process starts in ~20 ms: its start-up
is inside the timed window of `run.py`.

Usage: worker.py --socket PATH [--worker-id N] DIR
Prints `worker N: sent M scenes from F logs` on stderr at the end.
"""

import argparse
import glob
import mmap
import os
import socket
import struct
import sys
import time

LOG_MAGIC = b"TSRALOG\0"
LOG_HEADER = 16
MSG_HEADER = 192
MSG_MAGIC = 0x41525354
U64 = struct.Struct("<Q")


def connect(path, timeout_s=10.0):
    """Connects to the aggregator, retrying while its socket does not exist yet."""
    deadline = time.monotonic() + timeout_s
    while True:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            s.connect(path)
            return s
        except (FileNotFoundError, ConnectionRefusedError):
            s.close()
            if time.monotonic() > deadline:
                raise
            time.sleep(0.005)


def send_log(sock, path, worker_id, seq):
    """Sends every complete record of one log; returns the next sequence number."""
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if size < LOG_HEADER:
            print(f"worker {worker_id}: {path}: too short for a log header; skipped", file=sys.stderr)
            return seq
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    try:
        if mm[:8] != LOG_MAGIC or struct.unpack_from("<I", mm, 8)[0] != 1:
            print(f"worker {worker_id}: {path}: not a version-1 prediction log; skipped", file=sys.stderr)
            return seq
        view = memoryview(mm)
        off = LOG_HEADER
        while off + 8 <= size:
            (plen,) = U64.unpack_from(mm, off)
            end = off + 8 + MSG_HEADER + plen
            if end > size:
                print(f"worker {worker_id}: {path}: torn record at byte {off}; next file", file=sys.stderr)
                break
            header = bytearray(view[off + 8 : off + 8 + MSG_HEADER])
            if struct.unpack_from("<I", header, 0)[0] != MSG_MAGIC:
                print(f"worker {worker_id}: {path}: bad message magic at byte {off}; next file", file=sys.stderr)
                break
            struct.pack_into("<I", header, 8, worker_id)
            struct.pack_into("<Q", header, 16, seq)
            sock.sendall(U64.pack(MSG_HEADER + plen) + header)
            sock.sendall(view[off + 8 + MSG_HEADER : end])
            seq += 1
            off = end + (-plen % 8)
        view.release()
    finally:
        mm.close()
    return seq


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--socket", required=True, help="the aggregator's Unix socket")
    ap.add_argument("--worker-id", type=int, default=0)
    ap.add_argument("dir", help="directory of prediction logs (*.tpl)")
    args = ap.parse_args()
    files = sorted(glob.glob(os.path.join(args.dir, "*.tpl")))
    if not files:
        sys.exit(f"worker {args.worker_id}: {args.dir} holds no prediction logs (*.tpl)")
    sock = connect(args.socket)
    # A larger send buffer lets the kernel take a whole 0.5 MB message per call.
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
    seq = 0
    for path in files:
        seq = send_log(sock, path, args.worker_id, seq)
    sock.shutdown(socket.SHUT_WR)
    sock.close()
    print(f"worker {args.worker_id}: sent {seq} scenes from {len(files)} logs", file=sys.stderr)


if __name__ == "__main__":
    main()
