"""An S3-compatible server for the object-store tests (tests/integration/object_store.rs), and a
small client to look at what Tessera wrote there.

  s3.py serve PORT DOWN_S      moto's S3 (the `moto[server]` package) on 127.0.0.1:PORT
  s3.py mkbucket URL BUCKET     create a bucket
  s3.py get URL BUCKET KEY OUT  write an object's bytes to OUT (exit 3 if there is none)
  s3.py delete URL BUCKET KEY   delete an object
  s3.py list URL BUCKET PREFIX  print the keys under PREFIX, one per line

Why moto, through this wrapper (docs/design/beyond-one-host.md, section 2): it is the only
S3-compatible server installable here that honours put-if-absent (`If-None-Match: *`,
412 on a second PUT) and `If-Match`; stock moto checks and stores without a lock, so the
wrapper serves one request at a time, which makes put-if-absent atomic as on S3. moto keeps
its objects in memory, so a restart of the process would lose them: SIGUSR1 instead shuts the
HTTP listener down (open connections drop, new ones are refused) for DOWN_S seconds and then
listens again on the same port with every object kept — what a client sees of a durable
server restarted mid-commit. The server prints "listening on PORT" each time it listens.
"""

import signal
import sys
import threading
import time

CREDENTIALS = {"aws_access_key_id": "test", "aws_secret_access_key": "test", "region_name": "us-east-1"}


def serve(port, down_s):
    from moto.moto_server.werkzeug_app import DomainDispatcherApplication, MotoRequestHandler, create_backend_app
    from werkzeug.serving import make_server

    app = DomainDispatcherApplication(create_backend_app)
    lock = threading.Lock()

    def serial(environ, start_response):
        with lock:  # one request at a time; the whole body is built inside the lock
            return list(app(environ, start_response))

    restart = threading.Event()
    signal.signal(signal.SIGUSR1, lambda *_: restart.set())
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    while True:
        server = make_server("127.0.0.1", port, serial, threaded=True, request_handler=MotoRequestHandler)
        print(f"listening on {port}", flush=True)
        t = threading.Thread(target=server.serve_forever, daemon=True)
        t.start()
        restart.wait()
        restart.clear()
        server.shutdown()
        server.server_close()
        t.join()
        print(f"down for {down_s} s", flush=True)
        time.sleep(down_s)


def client(url):
    import boto3

    return boto3.client("s3", endpoint_url=url, **CREDENTIALS)


def main():
    cmd, args = sys.argv[1], sys.argv[2:]
    if cmd == "serve":
        serve(int(args[0]), float(args[1]))
    elif cmd == "mkbucket":
        client(args[0]).create_bucket(Bucket=args[1])
    elif cmd == "get":
        c = client(args[0])
        try:
            body = c.get_object(Bucket=args[1], Key=args[2])["Body"].read()
        except c.exceptions.NoSuchKey:
            sys.exit(3)
        with open(args[3], "wb") as fh:
            fh.write(body)
    elif cmd == "delete":
        client(args[0]).delete_object(Bucket=args[1], Key=args[2])
    elif cmd == "list":
        r = client(args[0]).list_objects_v2(Bucket=args[1], Prefix=args[2])
        for o in r.get("Contents", []):
            print(o["Key"])
    else:
        sys.exit(f"unknown command {cmd}")


if __name__ == "__main__":
    main()
