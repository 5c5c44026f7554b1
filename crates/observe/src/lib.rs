//! The operations endpoint of Tessera's long-running processes: `GET /metrics` (Prometheus
//! text format 0.0.4), `GET /healthz` (200 while the process says it is alive and its loop is
//! not wedged, else 503) and `GET /readyz` (200 while it says it is ready, else 503); a 503
//! names the reason in its body.
//!
//! Design choice: a std-only HTTP/1.1 server on one thread ([`Endpoint`]), no async runtime
//! and no HTTP crate, and the metrics encoded by `prometheus-client` (no default features:
//! three small crates, against the `metrics` exporter's HTTP stack).
//! Scrapes are rare (seconds apart) and tiny, so one connection at a time is enough. Each
//! connection gets one answer and is closed (`Connection: close`); a request head larger
//! than [`MAX_HEAD`] is refused (431), a client that sends or reads nothing for
//! [`IO_TIMEOUT`] is dropped. Only `GET` is served (405 with `Allow: GET` otherwise); any
//! other path is 404. The routing is the pure [`respond`], tested without a socket.
//!
//! What to report comes from the process through [`Probes`]; [`WorkerMetrics`] is the
//! workers' implementation (the aggregator's lives in `tessera_aggregate::Metrics`).

mod worker;

pub use worker::{SEND_BUCKETS, WorkerMetrics};

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::time::Duration;

/// The `Content-Type` of `/metrics`: the Prometheus text exposition format 0.0.4.
pub const METRICS_CONTENT_TYPE: &str = "text/plain; version=0.0.4; charset=utf-8";

/// The longest request head read (request line and headers), in bytes.
pub const MAX_HEAD: usize = 8 * 1024;

/// How long a connection may stay silent while it is read or written.
pub const IO_TIMEOUT: Duration = Duration::from_secs(2);

/// What a process reports on its endpoint.
pub trait Probes: Send + Sync + 'static {
    /// The body of `/metrics`, in the Prometheus text format 0.0.4.
    fn metrics(&self) -> String;
    /// `Ok`: `/healthz` answers 200; `Err(why)`: 503 with `why` in the body.
    fn health(&self) -> Result<(), String>;
    /// `Ok`: `/readyz` answers 200; `Err(why)`: 503 with `why` in the body.
    fn ready(&self) -> Result<(), String>;
}

/// The endpoint's address could not be bound.
#[derive(Debug, thiserror::Error)]
#[error("{addr}: cannot bind: {source}")]
pub struct BindError {
    /// The address as given.
    pub addr: String,
    /// Why.
    #[source]
    pub source: std::io::Error,
}

/// A bound endpoint, not yet serving.
#[derive(Debug)]
pub struct Endpoint {
    listener: TcpListener,
    addr: SocketAddr,
}

impl Endpoint {
    /// Binds `addr` (`HOST:PORT`; port 0 picks a free port, see [`Endpoint::local_addr`]).
    pub fn bind(addr: &str) -> Result<Endpoint, BindError> {
        let err = |source| BindError { addr: addr.to_owned(), source };
        let listener = TcpListener::bind(addr).map_err(err)?;
        let addr = listener.local_addr().map_err(err)?;
        Ok(Endpoint { listener, addr })
    }

    /// The address bound (with the port chosen when 0 was asked for).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Serves `probes` on a thread of its own (`tessera-observe`) for the rest of the
    /// process. A failed connection is logged at `debug` and does not stop the server.
    pub fn serve(self, probes: impl Probes) -> std::io::Result<std::thread::JoinHandle<()>> {
        std::thread::Builder::new().name("tessera-observe".into()).spawn(move || {
            for stream in self.listener.incoming() {
                let result = stream.and_then(|s| answer(s, &probes));
                if let Err(e) = result {
                    tracing::debug!("{}: a connection failed: {e}", self.addr);
                }
            }
        })
    }
}

/// Reads one request from `stream`, answers it and closes the connection.
fn answer(mut stream: TcpStream, probes: &dyn Probes) -> std::io::Result<()> {
    stream.set_read_timeout(Some(IO_TIMEOUT))?;
    stream.set_write_timeout(Some(IO_TIMEOUT))?;
    let head = read_head(&mut stream)?;
    let response = match head {
        Some(head) => respond(&head, probes),
        None => Response::text(431, "Request Header Fields Too Large", "request head too large\n"),
    };
    response.write_to(&mut stream)?;
    stream.flush()?;
    let _ = stream.shutdown(std::net::Shutdown::Write);
    // Read what the client still sends (the rest of a refused head) until it closes, so
    // that closing with unread data does not reset the connection before it read the
    // answer. Bounded by the read timeout and 64 KiB.
    let _ = std::io::copy(&mut (&stream).take(64 * 1024), &mut std::io::sink());
    Ok(())
}

/// The request head up to and including the blank line (`None`: more than [`MAX_HEAD`]
/// bytes). A client that closes early gets what it sent parsed (and most likely a 400).
fn read_head(stream: &mut impl Read) -> std::io::Result<Option<Vec<u8>>> {
    let mut head = Vec::with_capacity(512);
    let mut buf = [0u8; 1024];
    loop {
        if let Some(end) = head.windows(4).position(|w| w == b"\r\n\r\n") {
            head.truncate(end + 4);
            return Ok(Some(head));
        }
        if head.len() > MAX_HEAD {
            return Ok(None);
        }
        let n = stream.read(&mut buf)?;
        if n == 0 {
            return Ok(Some(head));
        }
        head.extend_from_slice(&buf[..n]);
    }
}

/// An answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Response {
    /// Status code.
    pub status: u16,
    /// Reason phrase.
    pub reason: &'static str,
    /// `Content-Type`.
    pub content_type: &'static str,
    /// Extra headers (`Allow` on a 405).
    pub headers: Vec<(&'static str, &'static str)>,
    /// Body.
    pub body: String,
}

impl Response {
    fn text(status: u16, reason: &'static str, body: &str) -> Response {
        Response {
            status,
            reason,
            content_type: "text/plain; charset=utf-8",
            headers: Vec::new(),
            body: body.to_owned(),
        }
    }

    /// Writes the status line, headers (`Content-Length`, `Connection: close` always) and
    /// body.
    pub fn write_to(&self, w: &mut impl Write) -> std::io::Result<()> {
        let mut head = format!(
            "HTTP/1.1 {} {}\r\nContent-Type: {}\r\nContent-Length: {}\r\nConnection: close\r\n",
            self.status,
            self.reason,
            self.content_type,
            self.body.len()
        );
        for (name, value) in &self.headers {
            head.push_str(&format!("{name}: {value}\r\n"));
        }
        head.push_str("\r\n");
        w.write_all(head.as_bytes())?;
        w.write_all(self.body.as_bytes())
    }
}

/// The answer to a request head: routing and method checks, no I/O.
pub fn respond(head: &[u8], probes: &dyn Probes) -> Response {
    let bad = || Response::text(400, "Bad Request", "bad request\n");
    let Some(line) = head.split(|&b| b == b'\n').next() else { return bad() };
    let Ok(line) = std::str::from_utf8(line) else { return bad() };
    let mut parts = line.trim_end_matches('\r').split(' ');
    let (Some(method), Some(target), Some(version), None) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return bad();
    };
    if method.is_empty() || !target.starts_with('/') || !version.starts_with("HTTP/1.") {
        return bad();
    }
    let path = target.split('?').next().unwrap_or(target);
    if !matches!(path, "/metrics" | "/healthz" | "/readyz") {
        return Response::text(404, "Not Found", "not found: try /metrics, /healthz or /readyz\n");
    }
    if method != "GET" {
        let mut r = Response::text(405, "Method Not Allowed", "only GET is served\n");
        r.headers.push(("Allow", "GET"));
        return r;
    }
    let probe = |result: Result<(), String>, ok: &str| match result {
        Ok(()) => Response::text(200, "OK", &format!("{ok}\n")),
        Err(why) => Response::text(503, "Service Unavailable", &format!("{why}\n")),
    };
    match path {
        "/metrics" => {
            Response { content_type: METRICS_CONTENT_TYPE, ..Response::text(200, "OK", &probes.metrics()) }
        }
        "/healthz" => probe(probes.health(), "ok"),
        _ => probe(probes.ready(), "ready"),
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};

    use super::*;

    #[derive(Clone, Default)]
    struct Fake(Arc<AtomicBool>);

    impl Probes for Fake {
        fn metrics(&self) -> String {
            "# TYPE x_total counter\nx_total 3\n".into()
        }
        fn health(&self) -> Result<(), String> {
            Ok(())
        }
        fn ready(&self) -> Result<(), String> {
            if self.0.load(Ordering::Relaxed) { Ok(()) } else { Err("not ready: starting".into()) }
        }
    }

    fn get(path: &str) -> Vec<u8> {
        format!("GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").into_bytes()
    }

    #[test]
    fn routes_get_requests_and_refuses_the_rest() {
        let p = Fake::default();
        let r = respond(&get("/metrics"), &p);
        assert_eq!((r.status, r.content_type), (200, METRICS_CONTENT_TYPE));
        assert_eq!(r.body, "# TYPE x_total counter\nx_total 3\n");
        assert_eq!(respond(&get("/metrics?name=x"), &p).status, 200, "a query string is ignored");
        assert_eq!(respond(&get("/healthz"), &p).status, 200);
        let r = respond(&get("/readyz"), &p);
        assert_eq!((r.status, r.body.as_str()), (503, "not ready: starting\n"), "not ready yet, and why");
        p.0.store(true, Ordering::Relaxed);
        assert_eq!(respond(&get("/readyz"), &p).status, 200);
        assert_eq!(respond(&get("/"), &p).status, 404);
        assert_eq!(respond(&get("/metricsx"), &p).status, 404);
        let post = respond(b"POST /metrics HTTP/1.1\r\nContent-Length: 0\r\n\r\n", &p);
        assert_eq!((post.status, post.headers.clone()), (405, vec![("Allow", "GET")]));
        assert_eq!(respond(b"HEAD /healthz HTTP/1.1\r\n\r\n", &p).status, 405);
        assert_eq!(respond(b"DELETE /nowhere HTTP/1.1\r\n\r\n", &p).status, 404);
        for garbage in [
            &b""[..],
            b"\r\n\r\n",
            b"GET\r\n\r\n",
            b"GET /metrics\r\n\r\n",
            b"GET metrics HTTP/1.1\r\n\r\n",
            b"GET /metrics SMTP/1.0\r\n\r\n",
            b"\xff\xfe /x HTTP/1.1\r\n\r\n",
        ] {
            assert_eq!(respond(garbage, &p).status, 400, "{:?}", String::from_utf8_lossy(garbage));
        }
    }

    /// Over a real socket: status line, headers and body as a client sees them.
    fn exchange(addr: SocketAddr, request: &[u8]) -> String {
        let mut s = TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(30))).unwrap(); // a watchdog
        s.write_all(request).unwrap();
        let mut out = String::new();
        s.read_to_string(&mut out).unwrap(); // ends because the server closes
        out
    }

    #[test]
    fn serves_over_tcp_with_content_length_and_connection_close() {
        let endpoint = Endpoint::bind("127.0.0.1:0").unwrap();
        let addr = endpoint.local_addr();
        assert_ne!(addr.port(), 0);
        endpoint.serve(Fake::default()).unwrap();
        let out = exchange(addr, &get("/metrics"));
        let (head, body) = out.split_once("\r\n\r\n").unwrap();
        assert!(head.starts_with("HTTP/1.1 200 OK\r\n"), "{head}");
        assert!(head.contains("\r\nContent-Type: text/plain; version=0.0.4; charset=utf-8\r\n"), "{head}");
        assert!(head.contains("\r\nConnection: close"), "{head}");
        assert!(head.contains(&format!("\r\nContent-Length: {}", body.len())), "{head}");
        assert_eq!(body, "# TYPE x_total counter\nx_total 3\n");
        let out = exchange(addr, b"PUT /readyz HTTP/1.1\r\n\r\n");
        assert!(
            out.starts_with("HTTP/1.1 405 Method Not Allowed\r\n") && out.contains("\r\nAllow: GET\r\n"),
            "{out}"
        );
        assert!(exchange(addr, &get("/nope")).starts_with("HTTP/1.1 404 Not Found\r\n"));
        // A head that never ends is refused once it passes the limit.
        let huge = format!("GET /metrics HTTP/1.1\r\nX: {}\r\n", "a".repeat(MAX_HEAD));
        assert!(exchange(addr, huge.as_bytes()).starts_with("HTTP/1.1 431 "));
        // The server is still there after all of that.
        assert!(exchange(addr, &get("/healthz")).starts_with("HTTP/1.1 200 OK\r\n"));
    }

    #[test]
    fn a_taken_address_names_itself() {
        let first = Endpoint::bind("127.0.0.1:0").unwrap();
        let addr = first.local_addr().to_string();
        let e = Endpoint::bind(&addr).unwrap_err();
        assert!(e.to_string().starts_with(&format!("{addr}: cannot bind: ")), "{e}");
        assert!(
            Endpoint::bind("not an address")
                .unwrap_err()
                .to_string()
                .starts_with("not an address: cannot bind")
        );
    }
}
