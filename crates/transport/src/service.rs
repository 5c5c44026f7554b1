//! Opening the node and the two services, identically in every process.

use std::io;
use std::path::{Path, PathBuf};

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use tessera_message::{HEADER_TYPE_NAME, PredictionHeader};

use crate::config::{ServiceOptions, TransportConfig};
use crate::error::OpenError;

/// The iceoryx2 service type: thread-safe ports, so a received sample is `Send` and can be
/// scored on another thread without a copy. It interoperates with `ipc::Service` peers and
/// with the Python binding.
pub type Ipc = ipc_threadsafe::Service;

/// The user header as iceoryx2 sees it: the message crate's header under its
/// cross-language type name.
#[repr(transparent)]
#[derive(Debug, Clone, Copy)]
pub(crate) struct WireHeader(pub PredictionHeader);

impl Default for WireHeader {
    fn default() -> Self {
        Self(PredictionHeader::zeroed())
    }
}

// SAFETY: `PredictionHeader` is `repr(C)`, 192 bytes of integers, floats and a byte array with
// no padding, no pointers and no handles (see tessera_message::header); `repr(transparent)`
// keeps that layout. The Python ctypes mirror is checked against the spec by the tests.
unsafe impl ZeroCopySend for WireHeader {
    unsafe fn type_name() -> &'static str {
        HEADER_TYPE_NAME
    }
}

pub(crate) type PubSub = publish_subscribe::PortFactory<Ipc, [u8], WireHeader>;
pub(crate) type Events = event::PortFactory<Ipc>;

/// A node with both services open.
#[derive(Debug)]
pub(crate) struct Opened {
    pub node: Node<Ipc>,
    pub pubsub: PubSub,
    pub events: Events,
    /// Subscribers confirm their connections here (see `event_ids::CONNECTED`).
    pub connected: Events,
    pub options: ServiceOptions,
}

/// Wraps an iceoryx2 error of `step` on `service`.
pub(crate) fn fail<E: std::error::Error + Send + Sync + 'static>(
    service: &str,
    step: &'static str,
) -> impl FnOnce(E) -> OpenError {
    let service = service.to_owned();
    move |e| OpenError::Iceoryx { service, step, source: Box::new(e) }
}

/// The directories iceoryx2 creates its files in: its root (`/tmp/iceoryx2/`), the node and
/// service directories under it, and the shared-memory directory (`/dev/shm/`).
fn iceoryx2_dirs(cfg: &Config) -> Vec<PathBuf> {
    let g = &cfg.global;
    [g.root_path().to_string(), g.node_dir().to_string(), g.service_dir().to_string()]
        .into_iter()
        .chain([iceoryx2_bb_posix::config::SHARED_MEMORY_DIRECTORY.to_string()])
        .map(PathBuf::from)
        .collect()
}

/// Whether this process may list, create and remove files in `dir` (`Ok` also when it does
/// not exist: iceoryx2 creates it).
fn accessible(dir: &Path) -> io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let Ok(c) = std::ffi::CString::new(dir.as_os_str().as_bytes()) else { return Ok(()) };
    let mode = libc::R_OK | libc::W_OK | libc::X_OK;
    // SAFETY: `c` is a NUL-terminated path that outlives the call; faccessat only reads it.
    if unsafe { libc::faccessat(libc::AT_FDCWD, c.as_ptr(), mode, libc::AT_EACCESS) } == 0 {
        return Ok(());
    }
    match io::Error::last_os_error() {
        e if e.kind() == io::ErrorKind::NotFound => Ok(()),
        e => Err(e),
    }
}

/// The error of a failed node creation on `service`. iceoryx2 reports a directory this
/// process may not use as `InternalError` (or, sometimes, `InsufficientPermissions`): the
/// first of `dirs` that `access` refuses makes it [`OpenError::PermissionDenied`]; any
/// other failure stays iceoryx2's.
pub(crate) fn node_failure(
    service: &str,
    e: NodeCreationFailure,
    dirs: &[PathBuf],
    access: impl Fn(&Path) -> io::Result<()>,
) -> OpenError {
    let permission = |path: &Path, problem: String| OpenError::PermissionDenied {
        service: service.to_owned(),
        path: path.display().to_string(),
        problem,
    };
    if matches!(e, NodeCreationFailure::InternalError | NodeCreationFailure::InsufficientPermissions) {
        for dir in dirs {
            if let Err(denied) = access(dir) {
                return permission(dir, denied.to_string());
            }
        }
        if let (NodeCreationFailure::InsufficientPermissions, Some(root)) = (e, dirs.first()) {
            return permission(root, e.to_string());
        }
    }
    fail(service, "node")(e)
}

/// Creates a node named `node_name` with the prefix of `o` (which also removes the resources
/// of dead nodes).
pub(crate) fn open_node(o: &ServiceOptions, node_name: &str) -> Result<Node<Ipc>, OpenError> {
    let name = o.service_name.as_str();
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(o.prefix.as_bytes()).map_err(fail(name, "prefix"))?;
    NodeBuilder::new()
        .name(&NodeName::new(node_name).map_err(fail(name, "node name"))?)
        .config(&cfg)
        .create::<Ipc>()
        .map_err(|e| node_failure(name, e, &iceoryx2_dirs(&cfg), accessible))
}

/// Creates a node named `node_name` and opens (or creates) both services with the options
/// of `config`. Creating the node also removes the resources of dead nodes.
pub(crate) fn open(config: &TransportConfig, node_name: &str) -> Result<Opened, OpenError> {
    config.validate()?;
    let o = config.service_options();
    let name = o.service_name.as_str();
    let node = open_node(&o, node_name)?;
    let service_name = ServiceName::new(name).map_err(fail(name, "service name"))?;
    let pubsub = node
        .service_builder(&service_name)
        .publish_subscribe::<[u8]>()
        .user_header::<WireHeader>()
        .payload_alignment(Alignment::new(o.payload_alignment).expect("64 is a power of two"))
        .max_publishers(o.max_publishers)
        .max_subscribers(o.max_subscribers)
        .subscriber_max_buffer_size(o.subscriber_max_buffer_size)
        .subscriber_max_borrowed_samples(o.subscriber_max_borrowed_samples)
        .history_size(o.history_size)
        .enable_safe_overflow(o.enable_safe_overflow)
        .max_nodes(o.max_nodes)
        .open_or_create()
        .map_err(fail(name, "publish-subscribe service"))?;
    let [_, created, dropped, dead] = o.event_ids;
    let events = node
        .service_builder(&service_name)
        .event()
        .max_notifiers(o.max_notifiers)
        .max_listeners(o.max_listeners)
        .max_nodes(o.max_nodes)
        .notifier_created_event(EventId::new(created))
        .notifier_dropped_event(EventId::new(dropped))
        .notifier_dead_event(EventId::new(dead))
        .open_or_create()
        .map_err(fail(name, "event service"))?;
    let connected = node
        .service_builder(&ServiceName::new(&o.connected_service_name).map_err(fail(name, "service name"))?)
        .event()
        .max_notifiers(o.max_listeners)
        .max_listeners(o.max_notifiers)
        .max_nodes(o.max_nodes)
        .open_or_create()
        .map_err(fail(name, "connected event service"))?;
    Ok(Opened { node, pubsub, events, connected, options: o })
}

/// Whether SIGINT or SIGTERM arrived. iceoryx2 catches both in every process that opened a
/// node (so that shared memory is cleaned up), which means a worker's loop must ask: a
/// long-running worker (`worker replay --follow`) stops at its next step when this is true.
pub fn termination_requested() -> bool {
    iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 15.12: a user who may not use iceoryx2's directories gets iceoryx2's
    /// `NodeCreationFailure::InternalError`. The test process runs as root here (which may use
    /// any directory), so the access check is given as a function; the integration test
    /// `issue_15_12_an_aggregator_without_access_to_shared_memory_says_so` runs the binary as
    /// another user.
    #[test]
    fn issue_15_12_an_inaccessible_iceoryx2_directory_is_a_permission_error() {
        let dirs = iceoryx2_dirs(&Config::default());
        assert_eq!(dirs.first(), Some(&PathBuf::from("/tmp/iceoryx2/")), "{dirs:?}");
        assert!(dirs.contains(&PathBuf::from("/dev/shm/")), "{dirs:?}");
        let nodes = dirs[1].clone();
        let denied = |d: &Path| {
            if d == nodes { Err(io::Error::from_raw_os_error(libc::EACCES)) } else { Ok(()) }
        };
        let err = node_failure("p/predictions", NodeCreationFailure::InternalError, &dirs, denied);
        let OpenError::PermissionDenied { service, path, problem } = &err else {
            panic!("expected PermissionDenied, got {err:?}")
        };
        assert_eq!((service.as_str(), path.as_str()), ("p/predictions", nodes.to_str().unwrap()));
        assert!(problem.contains("Permission denied"), "{problem}");
        let text = err.to_string();
        for part in ["no permission", nodes.to_str().unwrap(), "Permission denied", "run every process"] {
            assert!(text.contains(part), "{part:?} in {text}");
        }
        assert_eq!(tessera_core::ErrorDomain::domain(&err), tessera_core::Domain::External);
        // iceoryx2's own verdict names the root when every directory looks accessible.
        let err =
            node_failure("p/predictions", NodeCreationFailure::InsufficientPermissions, &dirs, |_| Ok(()));
        assert!(
            matches!(&err, OpenError::PermissionDenied { path, .. } if path == "/tmp/iceoryx2/"),
            "{err:?}"
        );
        // Accessible directories: iceoryx2's error, unchanged.
        let err = node_failure("p/predictions", NodeCreationFailure::InternalError, &dirs, |_| Ok(()));
        assert!(matches!(err, OpenError::Iceoryx { step: "node", .. }), "{err:?}");
        let err = node_failure("p/predictions", NodeCreationFailure::SystemCorrupted, &dirs, denied);
        assert!(matches!(err, OpenError::Iceoryx { step: "node", .. }), "{err:?}");
    }

    #[test]
    fn the_access_check_passes_existing_and_missing_directories() {
        let tmp = std::env::temp_dir();
        accessible(&tmp).unwrap();
        accessible(&tmp.join("tessera-no-such-directory-h-transport")).unwrap();
    }
}
