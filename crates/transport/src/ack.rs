//! Commit acknowledgements: the aggregator tells every worker which of its scenes are durable.
//!
//! **A second publish-subscribe service, lossy on purpose.** The aggregator publishes on
//! `<service>/predictions/acks` (payload `[u8]`, no user header, safe overflow **on**), every
//! worker subscribes and keeps the entries of its own publisher. The aggregator never waits
//! for a slow worker: an acknowledgement a worker did not read in time is overwritten, and the
//! worker resends what stays unacknowledged (the aggregator's content hash makes the resend a
//! duplicate, acknowledged at once). Entries name the publisher by its iceoryx2 port id (the
//! sample's origin), not only its worker id: a restarted worker with the same id, numbering
//! from 0 again, cannot take a late acknowledgement of its predecessor's scene for its own.
//!
//! Wire format (little-endian; `schemas/transport.md`, "Acknowledgements"): a 32-byte header
//! — magic `"TACK"`, version 1, flags 0, entry count, 4 reserved bytes, the aggregator's
//! instance id (random, non-zero, new at every start), the message number — then
//! `count` 40-byte entries: publisher id (u128), first sequence (u64), worker id (u32),
//! count (u32; the run `first..first+count`), status (u8), 7 zero bytes. A message with no
//! entry is a heartbeat (every 200 ms): it tells the workers which aggregator instance is
//! alive, so that a worker resends everything sent to a previous instance at once.

use std::time::{SystemTime, UNIX_EPOCH};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::config::{ACK_ENTRY_LEN, ACK_HEADER_LEN, ACK_MAX_ENTRIES, ServiceOptions, TransportConfig};
use crate::error::OpenError;
use crate::service::{Ipc, fail, open_node};

/// `"TACK"`: the first four bytes of every acknowledgement message.
pub const ACK_MAGIC: u32 = u32::from_le_bytes(*b"TACK");
/// The acknowledgement wire format's version.
pub const ACK_VERSION: u16 = 1;

/// What became of one sent copy of a scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum AckStatus {
    /// This copy was accepted and is now committed (the commit record is durable).
    Committed = 1,
    /// This copy repeats a scene that is committed (now or earlier, from any worker): dropped,
    /// and the scene is durable.
    Duplicate = 2,
    /// This copy was refused for good — a conflict with the committed content, or the scorer
    /// refused the scene: resending it cannot help.
    Refused = 3,
}

impl AckStatus {
    fn from_u8(b: u8) -> Option<Self> {
        match b {
            1 => Some(Self::Committed),
            2 => Some(Self::Duplicate),
            3 => Some(Self::Refused),
            _ => None,
        }
    }

    /// Whether the scene is durable (committed or a duplicate of a committed one).
    pub fn is_durable(self) -> bool {
        self != Self::Refused
    }
}

/// A run of consecutive sequence numbers of one publisher, all with one status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AckEntry {
    /// The iceoryx2 id of the publisher that sent them (`ReceivedScene::origin`).
    pub origin: u128,
    /// Its worker id (informational: the origin decides).
    pub worker_id: u32,
    /// What became of them.
    pub status: AckStatus,
    /// The first sequence number of the run.
    pub first_sequence: u64,
    /// How many consecutive numbers from `first_sequence`.
    pub count: u32,
}

/// A decoded acknowledgement message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AckMessage {
    /// The publishing aggregator's instance id.
    pub instance: u64,
    /// Its message number (0, 1, 2, ... per instance).
    pub number: u64,
    /// The entries (none: a heartbeat).
    pub entries: Vec<AckEntry>,
}

/// A message on the acknowledgement service could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AckDecodeError {
    /// Shorter than its header, or than its header's entry count says.
    #[error("acknowledgement message of {len} bytes is too short (need {need})")]
    Short {
        /// Bytes received.
        len: usize,
        /// Bytes needed.
        need: usize,
    },
    /// Not `"TACK"`, or another version.
    #[error(
        "not an acknowledgement message of version {ACK_VERSION} (magic {magic:#010x}, version {version})"
    )]
    Foreign {
        /// The magic found.
        magic: u32,
        /// The version found.
        version: u16,
    },
    /// An entry's status byte is not 1, 2 or 3.
    #[error("acknowledgement entry {index}: unknown status {status}")]
    Status {
        /// The entry.
        index: usize,
        /// The byte.
        status: u8,
    },
}

/// Merges `entries` into runs: sorted by (origin, status, sequence), consecutive numbers of one
/// publisher with one status become one entry.
pub fn merge_runs(entries: &mut Vec<AckEntry>) {
    entries.sort_unstable_by_key(|e| (e.origin, e.status, e.first_sequence));
    let mut out: Vec<AckEntry> = Vec::with_capacity(entries.len());
    for e in entries.drain(..) {
        match out.last_mut() {
            Some(l)
                if l.origin == e.origin
                    && l.status == e.status
                    && l.first_sequence + u64::from(l.count) == e.first_sequence
                    && l.count.checked_add(e.count).is_some() =>
            {
                l.count += e.count
            }
            _ => out.push(e),
        }
    }
    *entries = out;
}

/// Bytes of a message with `n` entries.
pub fn encoded_len(n: usize) -> usize {
    ACK_HEADER_LEN + n * ACK_ENTRY_LEN
}

/// Writes a message into `out` (exactly [`encoded_len`]`(entries.len())` bytes).
pub fn encode(instance: u64, number: u64, entries: &[AckEntry], out: &mut [u8]) {
    assert_eq!(out.len(), encoded_len(entries.len()), "the buffer fits the message exactly");
    out[0..4].copy_from_slice(&ACK_MAGIC.to_le_bytes());
    out[4..6].copy_from_slice(&ACK_VERSION.to_le_bytes());
    out[6..8].copy_from_slice(&0u16.to_le_bytes());
    out[8..12].copy_from_slice(&(entries.len() as u32).to_le_bytes());
    out[12..16].copy_from_slice(&0u32.to_le_bytes());
    out[16..24].copy_from_slice(&instance.to_le_bytes());
    out[24..32].copy_from_slice(&number.to_le_bytes());
    for (e, b) in entries.iter().zip(out[ACK_HEADER_LEN..].chunks_exact_mut(ACK_ENTRY_LEN)) {
        b[0..16].copy_from_slice(&e.origin.to_le_bytes());
        b[16..24].copy_from_slice(&e.first_sequence.to_le_bytes());
        b[24..28].copy_from_slice(&e.worker_id.to_le_bytes());
        b[28..32].copy_from_slice(&e.count.to_le_bytes());
        b[32] = e.status as u8;
        b[33..40].fill(0);
    }
}

fn le<const N: usize>(b: &[u8], at: usize) -> [u8; N] {
    b[at..at + N].try_into().expect("in range: lengths are checked first")
}

/// Reads a message.
pub fn decode(bytes: &[u8]) -> Result<AckMessage, AckDecodeError> {
    if bytes.len() < ACK_HEADER_LEN {
        return Err(AckDecodeError::Short { len: bytes.len(), need: ACK_HEADER_LEN });
    }
    let magic = u32::from_le_bytes(le(bytes, 0));
    let version = u16::from_le_bytes(le(bytes, 4));
    if magic != ACK_MAGIC || version != ACK_VERSION {
        return Err(AckDecodeError::Foreign { magic, version });
    }
    let n = u32::from_le_bytes(le(bytes, 8)) as usize;
    let need = encoded_len(n);
    if bytes.len() < need {
        return Err(AckDecodeError::Short { len: bytes.len(), need });
    }
    let mut entries = Vec::with_capacity(n);
    for (index, b) in bytes[ACK_HEADER_LEN..need].chunks_exact(ACK_ENTRY_LEN).enumerate() {
        let status = AckStatus::from_u8(b[32]).ok_or(AckDecodeError::Status { index, status: b[32] })?;
        entries.push(AckEntry {
            origin: u128::from_le_bytes(le(b, 0)),
            first_sequence: u64::from_le_bytes(le(b, 16)),
            worker_id: u32::from_le_bytes(le(b, 24)),
            count: u32::from_le_bytes(le(b, 28)),
            status,
        });
    }
    Ok(AckMessage {
        instance: u64::from_le_bytes(le(bytes, 16)),
        number: u64::from_le_bytes(le(bytes, 24)),
        entries,
    })
}

/// The acknowledgement service, opened with the options every process derives.
pub(crate) type AckService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [u8], ()>;

/// Opens (or creates) the acknowledgement service on `node`.
pub(crate) fn open_service(node: &Node<Ipc>, o: &ServiceOptions) -> Result<AckService, OpenError> {
    let name = o.ack_service_name.as_str();
    node.service_builder(&ServiceName::new(name).map_err(fail(name, "service name"))?)
        .publish_subscribe::<[u8]>()
        .max_publishers(o.ack_max_publishers)
        .max_subscribers(o.ack_max_subscribers)
        .subscriber_max_buffer_size(o.ack_subscriber_max_buffer_size)
        .subscriber_max_borrowed_samples(o.ack_subscriber_max_borrowed_samples)
        .history_size(o.ack_history_size)
        .enable_safe_overflow(o.ack_enable_safe_overflow)
        .max_nodes(o.max_nodes)
        .open_or_create()
        .map_err(fail(name, "acknowledgement service"))
}

/// A worker's subscription to the acknowledgement service.
pub(crate) fn subscribe(
    service: &AckService,
    o: &ServiceOptions,
) -> Result<Subscriber<Ipc, [u8], ()>, OpenError> {
    service.subscriber_builder().create().map_err(fail(&o.ack_service_name, "acknowledgement subscriber"))
}

/// A random, non-zero instance id for an aggregator run (clock and process id mixed).
pub fn new_instance_id() -> u64 {
    let nanos = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
    let mut z = nanos ^ (u64::from(std::process::id()) << 32) ^ 0x9E37_79B9_7F4A_7C15;
    // SplitMix64's finaliser.
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)).max(1)
}

/// The aggregator's side: publishes acknowledgements and heartbeats, never waiting.
#[derive(Debug)]
pub struct AckPublisher {
    publisher: Publisher<Ipc, [u8], ()>,
    _service: AckService,
    _node: Node<Ipc>,
    instance: u64,
    number: u64,
    service_name: String,
}

impl AckPublisher {
    /// Opens the acknowledgement service of `config` (on a node of its own) and a publisher
    /// for an aggregator instance.
    pub fn open(config: &TransportConfig, instance: u64) -> Result<Self, OpenError> {
        config.validate()?;
        let o = config.service_options();
        let node = open_node(&o, "aggregator-acks")?;
        let service = open_service(&node, &o)?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(o.ack_max_slice_len)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(2)
            .create()
            .map_err(fail(&o.ack_service_name, "acknowledgement publisher"))?;
        Ok(Self {
            publisher,
            _service: service,
            _node: node,
            instance,
            number: 0,
            service_name: o.ack_service_name,
        })
    }

    /// This aggregator's instance id.
    pub fn instance(&self) -> u64 {
        self.instance
    }

    /// Publishes `entries` (any number: split into messages of [`ACK_MAX_ENTRIES`]); none is
    /// a heartbeat. A failure is logged, not returned: workers resend what stays unacknowledged.
    pub fn publish(&mut self, entries: &[AckEntry]) {
        let mut chunks: Vec<&[AckEntry]> = entries.chunks(ACK_MAX_ENTRIES).collect();
        if chunks.is_empty() {
            chunks.push(&[]);
        }
        for chunk in chunks {
            if let Err(e) = self.publish_one(chunk) {
                tracing::warn!(service = %self.service_name, "publishing acknowledgements failed: {e}");
            }
        }
    }

    fn publish_one(&mut self, entries: &[AckEntry]) -> Result<(), Box<dyn std::error::Error>> {
        let len = encoded_len(entries.len());
        let sample = self.publisher.loan_slice_uninit(len)?;
        let sample = sample.write_from_fn(|_| 0u8);
        let mut sample = sample;
        encode(self.instance, self.number, entries, sample.payload_mut());
        self.number += 1;
        sample.send()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(origin: u128, status: AckStatus, first: u64, count: u32) -> AckEntry {
        AckEntry { origin, worker_id: origin as u32, status, first_sequence: first, count }
    }

    #[test]
    fn a_message_round_trips_and_is_laid_out_as_specified() {
        let entries =
            vec![entry(7 << 64 | 3, AckStatus::Committed, 10, 5), entry(9, AckStatus::Refused, 2, 1)];
        let mut buf = vec![0xAA; encoded_len(2)];
        encode(42, 3, &entries, &mut buf);
        assert_eq!(&buf[0..4], b"TACK");
        assert_eq!(u32::from_le_bytes(buf[8..12].try_into().unwrap()), 2);
        assert_eq!(u64::from_le_bytes(buf[16..24].try_into().unwrap()), 42);
        let e0 = &buf[ACK_HEADER_LEN..ACK_HEADER_LEN + ACK_ENTRY_LEN];
        assert_eq!(u128::from_le_bytes(e0[0..16].try_into().unwrap()), 7 << 64 | 3);
        assert_eq!(u64::from_le_bytes(e0[16..24].try_into().unwrap()), 10);
        assert_eq!((e0[32], &e0[33..40]), (1, &[0u8; 7][..]));
        let m = decode(&buf).unwrap();
        assert_eq!(m, AckMessage { instance: 42, number: 3, entries });
    }

    #[test]
    fn bad_messages_are_typed_errors() {
        let mut buf = vec![0; encoded_len(1)];
        encode(1, 0, &[entry(1, AckStatus::Duplicate, 0, 1)], &mut buf);
        assert_eq!(decode(&buf[..20]), Err(AckDecodeError::Short { len: 20, need: ACK_HEADER_LEN }));
        assert_eq!(decode(&buf[..40]), Err(AckDecodeError::Short { len: 40, need: encoded_len(1) }));
        let mut bad = buf.clone();
        bad[ACK_HEADER_LEN + 32] = 9;
        assert_eq!(decode(&bad), Err(AckDecodeError::Status { index: 0, status: 9 }));
        bad[0] = b'X';
        assert!(matches!(decode(&bad), Err(AckDecodeError::Foreign { .. })));
    }

    #[test]
    fn runs_merge_per_publisher_and_status_only_when_consecutive() {
        use AckStatus::*;
        let mut v = vec![
            entry(1, Committed, 3, 1),
            entry(2, Committed, 0, 1),
            entry(1, Committed, 0, 3),
            entry(1, Duplicate, 4, 1),
            entry(1, Committed, 5, 2),
            entry(1, Committed, 4, 1),
        ];
        merge_runs(&mut v);
        assert_eq!(
            v,
            vec![entry(1, Committed, 0, 7), entry(1, Duplicate, 4, 1), entry(2, Committed, 0, 1)],
            "1's committed 0..4 and 4..7 join (4 appears twice: once committed, once a duplicate)"
        );
    }

    #[test]
    fn instance_ids_are_non_zero_and_differ() {
        let a = new_instance_id();
        std::thread::sleep(std::time::Duration::from_millis(1));
        assert_ne!(a, 0);
        assert_ne!(a, new_instance_id());
    }
}
