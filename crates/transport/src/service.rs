//! Opening the node and the two services, identically in every process.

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

/// Creates a node named `node_name` and opens (or creates) both services with the options
/// of `config`. Creating the node also removes the resources of dead nodes.
pub(crate) fn open(config: &TransportConfig, node_name: &str) -> Result<Opened, OpenError> {
    config.validate()?;
    let o = config.service_options();
    let name = o.service_name.as_str();
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(o.prefix.as_bytes()).map_err(fail(name, "prefix"))?;
    let node = NodeBuilder::new()
        .name(&NodeName::new(node_name).map_err(fail(name, "node name"))?)
        .config(&cfg)
        .create::<Ipc>()
        .map_err(fail(name, "node"))?;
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
