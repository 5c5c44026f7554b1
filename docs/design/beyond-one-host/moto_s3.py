"""A moto S3 server for tests, with two changes to the stock `moto_server`:

1. Requests are handled one at a time (a lock around the WSGI app). Stock moto checks
   `If-None-Match: *` and then stores the object without a lock, so two racing PUTs can both
   win; serialised, put-if-absent is atomic as on S3.
2. SIGUSR1 restarts the HTTP listener: it is shut down (open connections drop, new ones are
   refused) for RESTART_S seconds, then listens again on the same port with the objects
   kept (moto's state lives in this process). This is what a client sees of a durable
   server restarted mid-commit; moto has no on-disk persistence of its own.

Usage: moto_s3.py PORT [RESTART_S]
"""
import signal, sys, threading, time

from moto.moto_server.werkzeug_app import DomainDispatcherApplication, MotoRequestHandler, create_backend_app
from werkzeug.serving import make_server

port = int(sys.argv[1])
restart_s = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
app = DomainDispatcherApplication(create_backend_app)
lock = threading.Lock()


def serial(environ, start_response):
    with lock:
        # moto builds whole responses; materialise the body inside the lock.
        return list(app(environ, start_response))


server = None
restart = threading.Event()


def serve():
    global server
    while True:
        server = make_server("127.0.0.1", port, serial, threaded=True, request_handler=MotoRequestHandler)
        print(f"listening on {port}", flush=True)
        t = threading.Thread(target=server.serve_forever, daemon=True)
        t.start()
        restart.wait(); restart.clear()
        server.shutdown(); server.server_close(); t.join()
        print(f"down for {restart_s}s", flush=True)
        time.sleep(restart_s)


signal.signal(signal.SIGUSR1, lambda *_: restart.set())
serve()
