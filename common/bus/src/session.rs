//! The bus: one wrapper over a Zenoh session, typed by the wire protocol.
//!
//! * every key is under `armada/<run-id>/` ([`KeySpace`]);
//! * `put` publishes reliably with `CongestionControl::Block`, chunking messages larger
//!   than `bus.chunk_bytes`; `subscribe` reassembles, decodes, validates, and counts
//!   whatever it refuses in `armada_messages_rejected_total{reason}`;
//! * `query` / `serve` are typed request–reply over Zenoh queryables;
//! * each bus declares a liveliness token `alive/<role>/<id>`; [`Bus::alive`] lists them.
//!
//! The API is synchronous (Zenoh's `Wait`), so physics, training and replay threads call
//! it directly; callbacks run on Zenoh's threads and must hand work off quickly.
//! In-process mode is the same code with a session that has no network endpoints.

use armada_core::config::{BusConfig, BusMode, Config};
use armada_core::keys::KeySpace;
use armada_core::metrics::Metrics;
use armada_core::wire::{self, Chunk, DecodeError, Envelope, Message, MessageKind};
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use thiserror::Error;
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};

#[derive(Debug, Error)]
pub enum BusError {
    #[error("invalid Zenoh setting `{key}`={value}: {message}")]
    Setting {
        key: String,
        value: String,
        message: String,
    },
    #[error("cannot open the Zenoh session: {0}")]
    Open(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("no reply from `{key}` within {timeout:?}")]
    NoReply { key: String, timeout: Duration },
    #[error("bad reply from `{key}`: {source}")]
    BadReply { key: String, source: DecodeError },
    #[error("`{key}` answered with an error: {message}")]
    ErrorReply { key: String, message: String },
}

fn zerr(e: impl std::fmt::Display) -> BusError {
    BusError::Zenoh(e.to_string())
}

/// Builds the Zenoh configuration from Armada's bus section.
pub fn zenoh_config(cfg: &BusConfig) -> Result<zenoh::Config, BusError> {
    let mut z = zenoh::Config::default();
    let mut set = |key: &str, value: String| -> Result<(), BusError> {
        z.insert_json5(key, &value).map_err(|e| BusError::Setting {
            key: key.into(),
            value: value.clone(),
            message: e.to_string(),
        })
    };
    let (mode, listen, connect) = match cfg.mode {
        BusMode::InProcess => ("peer", vec![], vec![]),
        BusMode::Peer => ("peer", cfg.listen.clone(), cfg.connect.clone()),
        BusMode::Client => ("client", vec![], cfg.connect.clone()),
        BusMode::Router => ("router", cfg.listen.clone(), cfg.connect.clone()),
    };
    if cfg.mode == BusMode::Client && !cfg.listen.is_empty() {
        return Err(BusError::Setting {
            key: "bus.listen".into(),
            value: format!("{:?}", cfg.listen),
            message: "a client does not listen; use mode peer or router".into(),
        });
    }
    let json = |v: &[String]| serde_json::to_string(v).expect("strings serialise");
    set("mode", format!("\"{mode}\""))?;
    set("listen/endpoints", json(&listen))?;
    set("connect/endpoints", json(&connect))?;
    set(
        "scouting/multicast/enabled",
        (cfg.multicast_scouting && cfg.mode != BusMode::InProcess).to_string(),
    )?;
    if cfg.mode == BusMode::InProcess {
        set("scouting/gossip/enabled", "false".into())?;
    }
    // Endpoints are explicit: do not wait for scouting when the session opens.
    if !cfg.multicast_scouting {
        set("scouting/delay", "0".into())?;
    }
    // Start even if the other side is not up yet and keep connecting in the background
    // (timeout -1 with exit_on_failure off): senders keep unacknowledged data and the
    // learner retries its queries meanwhile.
    if cfg.mode != BusMode::InProcess {
        set("connect/timeout_ms", "-1".into())?;
        set("connect/exit_on_failure", "false".into())?;
    }
    for (k, v) in &cfg.zenoh {
        set(k, v.clone())?;
    }
    Ok(z)
}

/// A typed bus handle. Cheap to clone.
#[derive(Clone)]
pub struct Bus {
    inner: Arc<Inner>,
}

struct Inner {
    session: zenoh::Session,
    keys: KeySpace,
    role: String,
    id: String,
    /// `<id>.<incarnation>`: the sender id in every header. A restarted process is a
    /// new sender, so its sequence numbers start afresh without colliding.
    sender: String,
    chunk_bytes: usize,
    max_message_bytes: usize,
    reassembly: Limits,
    metrics: Metrics,
    next_message_id: AtomicU64,
    _token: zenoh::liveliness::LivelinessToken,
}

/// A declared publisher on one key: reliable, blocking under congestion, chunking.
pub struct Publisher {
    bus: Bus,
    publisher: zenoh::pubsub::Publisher<'static>,
}

impl Publisher {
    /// Publishes a typed message.
    pub fn put<T: Message>(&self, seq: u64, policy_version: u64, body: &T) -> Result<(), BusError> {
        let bytes = wire::encode(&self.bus.inner.sender, seq, policy_version, body);
        self.put_encoded(T::KIND, bytes)
    }

    /// Publishes an already encoded message of `kind`, chunked if large.
    pub fn put_encoded(&self, kind: MessageKind, bytes: Vec<u8>) -> Result<(), BusError> {
        if bytes.len() > self.bus.inner.chunk_bytes {
            return self
                .bus
                .put_encoded(self.publisher.key_expr().as_str(), kind, bytes);
        }
        self.bus.inner.metrics.sent(kind, bytes.len());
        self.put_raw(bytes)
    }

    /// Publishes raw bytes (no envelope).
    pub fn put_raw(&self, bytes: Vec<u8>) -> Result<(), BusError> {
        self.publisher.put(bytes).wait().map_err(zerr)
    }
}

/// Keeps a subscription or queryable alive; dropping it undeclares.
pub struct Subscription {
    _inner: Box<dyn Send + Sync>,
}

/// A query waiting for its reply; can be moved to another thread and answered later.
pub struct Responder {
    query: zenoh::query::Query,
    bus: Bus,
}

impl Responder {
    /// Sends the typed reply.
    pub fn reply<T: Message>(self, body: &T) {
        let bytes = wire::encode(&self.bus.inner.sender, 0, 0, body);
        self.bus.inner.metrics.sent(T::KIND, bytes.len());
        let key = self.query.key_expr().clone();
        if let Err(e) = self.query.reply(key, bytes).wait() {
            tracing::warn!("reply failed: {e}");
        }
    }

    /// Sends an error reply (the request was refused).
    pub fn reply_err(self, message: &str) {
        if let Err(e) = self.query.reply_err(message.to_string()).wait() {
            tracing::warn!("error reply failed: {e}");
        }
    }
}

/// A query sent with [`Bus::query_start`] whose reply has not been read yet.
pub struct PendingReply<R> {
    bus: Bus,
    key: String,
    timeout: Duration,
    replies: zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>,
    _reply: std::marker::PhantomData<fn() -> R>,
}

impl<R: Message> PendingReply<R> {
    /// Waits for the reply (at most the query's timeout) and decodes it.
    pub fn wait(self) -> Result<Envelope<R>, BusError> {
        let inner = &self.bus.inner;
        let key = self.key;
        match self.replies.recv() {
            Ok(reply) => match reply.into_result() {
                Ok(sample) => {
                    let b = sample.payload().to_bytes();
                    wire::decode::<R>(&b, inner.max_message_bytes).map_err(|source| {
                        inner.metrics.rejected(source.reason());
                        BusError::BadReply { key, source }
                    })
                }
                Err(err) => Err(BusError::ErrorReply {
                    key,
                    message: err
                        .payload()
                        .try_to_string()
                        .map(|s| s.into_owned())
                        .unwrap_or_default(),
                }),
            },
            Err(_) => Err(BusError::NoReply {
                key,
                timeout: self.timeout,
            }),
        }
    }
}

impl Bus {
    /// Opens a session for `role`/`id` with the run's key space, and announces it.
    pub fn open(cfg: &Config, role: &str, id: &str, metrics: &Metrics) -> Result<Self, BusError> {
        armada_core::keys::validate_chunk(role, "role").map_err(BusError::Open)?;
        armada_core::keys::validate_chunk(id, "process id").map_err(BusError::Open)?;
        let session = zenoh::open(zenoh_config(&cfg.bus)?)
            .wait()
            .map_err(|e| BusError::Open(e.to_string()))?;
        Self::with_session(session, cfg, role, id, metrics)
    }

    /// A second handle (other role, same process) on this bus's session: how the
    /// single-process run puts replay, learner and actors on one in-process session.
    pub fn attach(&self, cfg: &Config, role: &str, id: &str) -> Result<Self, BusError> {
        Self::with_session(
            self.inner.session.clone(),
            cfg,
            role,
            id,
            &self.inner.metrics,
        )
    }

    fn with_session(
        session: zenoh::Session,
        cfg: &Config,
        role: &str,
        id: &str,
        metrics: &Metrics,
    ) -> Result<Self, BusError> {
        let keys = KeySpace::new(&cfg.run.id);
        let token = session
            .liveliness()
            .declare_token(keys.alive(role, id))
            .wait()
            .map_err(zerr)?;
        Ok(Self {
            inner: Arc::new(Inner {
                session,
                keys,
                role: role.into(),
                id: id.into(),
                sender: format!("{id}.{}", incarnation()),
                chunk_bytes: cfg.bus.chunk_bytes,
                max_message_bytes: cfg.bus.max_message_bytes,
                reassembly: Limits::of(&cfg.bus),
                metrics: metrics.clone(),
                next_message_id: AtomicU64::new(0),
                _token: token,
            }),
        })
    }

    pub fn keys(&self) -> &KeySpace {
        &self.inner.keys
    }
    /// The process id (`alive/<role>/<id>`).
    pub fn id(&self) -> &str {
        &self.inner.id
    }
    /// The sender id in headers (`<id>.<incarnation>`); acks go to `acks/<sender id>`.
    pub fn sender_id(&self) -> &str {
        &self.inner.sender
    }
    pub fn role(&self) -> &str {
        &self.inner.role
    }
    pub fn metrics(&self) -> &Metrics {
        &self.inner.metrics
    }
    pub fn max_message_bytes(&self) -> usize {
        self.inner.max_message_bytes
    }

    /// Publishes a typed message (reliable, blocking under congestion), chunked if large.
    pub fn put<T: Message>(
        &self,
        key: &str,
        seq: u64,
        policy_version: u64,
        body: &T,
    ) -> Result<(), BusError> {
        let bytes = wire::encode(&self.inner.sender, seq, policy_version, body);
        self.put_encoded(key, T::KIND, bytes)
    }

    /// Publishes a small control message (an acknowledgement) ahead of bulk data:
    /// Zenoh's interactive-high priority queue, sent at once without batching
    /// (express), reliable and blocking under congestion as [`Bus::put`]. A replay
    /// that answers large sample requests would otherwise queue its acks behind the
    /// replies' fragments. Messages above `bus.chunk_bytes` go as [`Bus::put`] does.
    pub fn put_urgent<T: Message>(&self, key: &str, body: &T) -> Result<(), BusError> {
        let bytes = wire::encode(&self.inner.sender, 0, 0, body);
        if bytes.len() > self.inner.chunk_bytes {
            return self.put_encoded(key, T::KIND, bytes);
        }
        self.inner.metrics.sent(T::KIND, bytes.len());
        self.inner
            .session
            .put(key, bytes)
            .congestion_control(CongestionControl::Block)
            .priority(Priority::InteractiveHigh)
            .express(true)
            .wait()
            .map_err(zerr)
    }

    /// Publishes bytes that are already an encoded message of `kind`.
    pub fn put_encoded(
        &self,
        key: &str,
        kind: MessageKind,
        bytes: Vec<u8>,
    ) -> Result<(), BusError> {
        self.inner.metrics.sent(kind, bytes.len());
        if bytes.len() <= self.inner.chunk_bytes {
            return self.put_raw(key, bytes);
        }
        let message_id = self.inner.next_message_id.fetch_add(1, Ordering::Relaxed);
        let pieces: Vec<&[u8]> = bytes.chunks(self.inner.chunk_bytes).collect();
        let count = pieces.len() as u32;
        for (index, piece) in pieces.into_iter().enumerate() {
            let chunk = Chunk {
                message_id,
                index: index as u32,
                count,
                total_len: bytes.len() as u64,
                data: serde_bytes::ByteBuf::from(piece.to_vec()),
            };
            self.put_raw(key, wire::encode(&self.inner.sender, 0, 0, &chunk))?;
        }
        Ok(())
    }

    /// A declared publisher for a hot key (no per-message key resolution).
    pub fn publisher(&self, key: &str) -> Result<Publisher, BusError> {
        let publisher = self
            .inner
            .session
            .declare_publisher(key.to_string())
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(zerr)?;
        Ok(Publisher {
            bus: self.clone(),
            publisher,
        })
    }

    /// Publishes raw bytes (no envelope): benchmarks and bad-input tests.
    pub fn put_raw(&self, key: &str, bytes: Vec<u8>) -> Result<(), BusError> {
        self.inner
            .session
            .put(key, bytes)
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(zerr)
    }

    /// Subscribes to `key`; `handler` gets every valid `T` message. Invalid ones are
    /// dropped and counted. Chunked messages are reassembled first.
    pub fn subscribe<T, F>(&self, key: &str, handler: F) -> Result<Subscription, BusError>
    where
        T: Message + Send + 'static,
        F: Fn(Envelope<T>) + Send + Sync + 'static,
    {
        self.subscribe_with_bytes::<T, _>(key, move |env, _| handler(env))
    }

    /// As [`subscribe`](Self::subscribe), also handing over the message's encoded bytes
    /// (the replay logs them as they arrived instead of encoding them again).
    pub fn subscribe_with_bytes<T, F>(
        &self,
        key: &str,
        handler: F,
    ) -> Result<Subscription, BusError>
    where
        T: Message + Send + 'static,
        F: Fn(Envelope<T>, Vec<u8>) + Send + Sync + 'static,
    {
        let bus = self.clone();
        let reassembly = Mutex::new(Reassembly::default());
        let sub = self
            .inner
            .session
            .declare_subscriber(key)
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                if let Some((env, whole)) = bus.decode_or_reassemble::<T>(bytes, &reassembly) {
                    handler(env, whole);
                }
            })
            .wait()
            .map_err(zerr)?;
        Ok(Subscription {
            _inner: Box::new(sub),
        })
    }

    /// Subscribes to raw payloads (benchmarks).
    pub fn subscribe_raw<F>(&self, key: &str, handler: F) -> Result<Subscription, BusError>
    where
        F: Fn(&[u8]) + Send + Sync + 'static,
    {
        let sub = self
            .inner
            .session
            .declare_subscriber(key)
            .callback(move |sample| handler(&sample.payload().to_bytes()))
            .wait()
            .map_err(zerr)?;
        Ok(Subscription {
            _inner: Box::new(sub),
        })
    }

    fn decode_or_reassemble<T: Message>(
        &self,
        bytes: std::borrow::Cow<'_, [u8]>,
        reassembly: &Mutex<Reassembly>,
    ) -> Option<(Envelope<T>, Vec<u8>)> {
        let max = self.inner.max_message_bytes;
        let whole = match wire::decode_header(&bytes, max) {
            Ok((h, _)) if h.kind == MessageKind::Chunk => {
                let chunk = match wire::decode::<Chunk>(&bytes, max) {
                    Ok(c) => c,
                    Err(e) => return self.reject(e),
                };
                let mut r = reassembly.lock().unwrap_or_else(|p| p.into_inner());
                match r.add(chunk, self.inner.reassembly) {
                    Ok(Some(done)) => done,
                    Ok(None) => return None,
                    Err(e) => return self.reject(e),
                }
            }
            // Owned already when Zenoh reassembled fragments: no second copy then.
            Ok(_) => bytes.into_owned(),
            Err(e) => return self.reject(e),
        };
        match wire::decode::<T>(&whole, max) {
            Ok(env) => {
                self.inner.metrics.received(T::KIND);
                Some((env, whole))
            }
            Err(e) => self.reject(e),
        }
    }

    fn reject<T>(&self, e: DecodeError) -> Option<T> {
        tracing::debug!("dropped a message: {e}");
        self.inner.metrics.rejected(e.reason());
        None
    }

    /// Typed request–reply: sends `request` to the queryable on `key` and waits at
    /// most `timeout` for the first reply.
    pub fn query<Q: Message, R: Message>(
        &self,
        key: &str,
        request: &Q,
        timeout: Duration,
    ) -> Result<Envelope<R>, BusError> {
        self.query_start(key, request, timeout)?.wait()
    }

    /// Sends `request` without waiting: the reply is collected with
    /// [`PendingReply::wait`]. Several queries in flight overlap the replier's work
    /// with the transfer and decoding of earlier replies (as Reverb's samplers keep
    /// several requests in flight).
    pub fn query_start<Q: Message, R: Message>(
        &self,
        key: &str,
        request: &Q,
        timeout: Duration,
    ) -> Result<PendingReply<R>, BusError> {
        let bytes = wire::encode(&self.inner.sender, 0, 0, request);
        self.inner.metrics.sent(Q::KIND, bytes.len());
        let replies = self
            .inner
            .session
            .get(key)
            .payload(bytes)
            .timeout(timeout)
            .wait()
            .map_err(zerr)?;
        Ok(PendingReply {
            bus: self.clone(),
            key: key.into(),
            timeout,
            replies,
            _reply: std::marker::PhantomData,
        })
    }

    /// Answers queries on `key`: `handler` gets each valid request with its responder.
    /// Invalid requests get an error reply and are counted.
    pub fn serve<Q, F>(&self, key: &str, handler: F) -> Result<Subscription, BusError>
    where
        Q: Message + Send + 'static,
        F: Fn(Envelope<Q>, Responder) + Send + Sync + 'static,
    {
        let bus = self.clone();
        let q = self
            .inner
            .session
            .declare_queryable(key)
            .callback(move |query| {
                let bytes = query
                    .payload()
                    .map(|p| p.to_bytes().into_owned())
                    .unwrap_or_default();
                let responder = Responder {
                    query,
                    bus: bus.clone(),
                };
                match wire::decode::<Q>(&bytes, bus.inner.max_message_bytes) {
                    Ok(env) => {
                        bus.inner.metrics.received(Q::KIND);
                        handler(env, responder)
                    }
                    Err(e) => {
                        bus.inner.metrics.rejected(e.reason());
                        responder.reply_err(&e.to_string());
                    }
                }
            })
            .wait()
            .map_err(zerr)?;
        Ok(Subscription {
            _inner: Box::new(q),
        })
    }

    /// Lists the processes alive on this run's bus as `(role, id)`.
    pub fn alive(&self, timeout: Duration) -> Result<Vec<(String, String)>, BusError> {
        let replies = self
            .inner
            .session
            .liveliness()
            .get(self.inner.keys.alive_all())
            .timeout(timeout)
            .wait()
            .map_err(zerr)?;
        let prefix = format!("{}/alive/", self.inner.keys.root());
        let mut out = vec![];
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                let k = sample.key_expr().as_str();
                if let Some(rest) = k.strip_prefix(&prefix)
                    && let Some((role, id)) = rest.split_once('/')
                {
                    out.push((role.to_string(), id.to_string()));
                }
            }
        }
        out.sort();
        out.dedup();
        Ok(out)
    }

    /// Calls `handler(role, id, alive)` whenever a process appears or disappears.
    pub fn watch_alive<F>(&self, handler: F) -> Result<Subscription, BusError>
    where
        F: Fn(&str, &str, bool) + Send + Sync + 'static,
    {
        let prefix = format!("{}/alive/", self.inner.keys.root());
        let sub = self
            .inner
            .session
            .liveliness()
            .declare_subscriber(self.inner.keys.alive_all())
            .callback(move |sample| {
                let k = sample.key_expr().as_str();
                if let Some((role, id)) = k.strip_prefix(&prefix).and_then(|r| r.split_once('/')) {
                    handler(role, id, sample.kind() == zenoh::sample::SampleKind::Put);
                }
            })
            .wait()
            .map_err(zerr)?;
        Ok(Subscription {
            _inner: Box::new(sub),
        })
    }
}

/// A number that differs between two starts of a process (and two buses of one):
/// milliseconds since the epoch, bumped to stay strictly increasing.
fn incarnation() -> u64 {
    static LAST: AtomicU64 = AtomicU64::new(0);
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0);
    let mut prev = LAST.load(Ordering::Relaxed);
    loop {
        let next = now.max(prev + 1);
        match LAST.compare_exchange(prev, next, Ordering::Relaxed, Ordering::Relaxed) {
            Ok(_) => return next,
            Err(p) => prev = p,
        }
    }
}

/// Partial chunked messages of one subscription, bounded in count (in all and per
/// sender), in bytes held ([`Limits::budget`]) and in age.
#[derive(Default)]
struct Reassembly {
    pending: HashMap<(String, u64), Partial>,
    /// Bytes of all pieces held.
    held: usize,
}

struct Partial {
    started: Instant,
    total_len: usize,
    count: u32,
    /// Pieces by index: memory grows with the bytes received, never with `count`.
    pieces: std::collections::BTreeMap<u32, Vec<u8>>,
    bytes: usize,
}

/// Most partial messages held at once per subscription.
const MAX_PARTIAL: usize = 64;
/// Most partial messages of one sender held at once.
const MAX_PARTIAL_PER_SENDER: usize = 8;
/// The smallest `bus.chunk_bytes` a sender may use (the config refuses less), so a
/// message of `n` bytes has at most `ceil(n / MIN_CHUNK_BYTES)` chunks.
const MIN_CHUNK_BYTES: u64 = 1024;

/// What a subscription's reassembly accepts.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Largest whole message.
    pub max: usize,
    /// Bytes of partial messages held at once.
    pub budget: usize,
    /// Age after which a partial message is dropped.
    pub timeout: Duration,
}

impl Limits {
    /// The limits of `cfg.bus`.
    pub fn of(cfg: &BusConfig) -> Self {
        Self {
            max: cfg.max_message_bytes,
            budget: cfg.reassembly_budget_bytes,
            timeout: Duration::from_secs_f64(cfg.chunk_timeout_s),
        }
    }
}

/// A subscription's reassembly on its own, for tools that feed it bytes (`armada
/// bench fuzz`): decodes a chunk envelope and adds it.
pub struct Reassembler {
    inner: Reassembly,
    limits: Limits,
}

impl Reassembler {
    pub fn new(limits: Limits) -> Self {
        Self {
            inner: Reassembly::default(),
            limits,
        }
    }

    /// The whole message once its last chunk arrived.
    pub fn add(&mut self, bytes: &[u8]) -> Result<Option<Vec<u8>>, DecodeError> {
        let chunk = wire::decode::<Chunk>(bytes, self.limits.max)?;
        self.inner.add(chunk, self.limits)
    }

    /// Bytes of partial messages held.
    pub fn held(&self) -> usize {
        self.inner.held
    }
}

impl Reassembly {
    fn add(
        &mut self,
        env: Envelope<Chunk>,
        limits: Limits,
    ) -> Result<Option<Vec<u8>>, DecodeError> {
        let now = Instant::now();
        let mut expired = 0;
        self.pending.retain(|_, p| {
            let keep = now.duration_since(p.started) < limits.timeout;
            if !keep {
                expired += p.bytes;
            }
            keep
        });
        self.held -= expired;
        let c = env.body;
        let invalid = |m: &str| DecodeError::Invalid {
            kind: "chunk",
            message: m.into(),
        };
        if c.total_len > limits.max as u64 {
            return Err(DecodeError::Oversized {
                len: c.total_len.min(usize::MAX as u64) as usize,
                max: limits.max,
            });
        }
        // Every piece but the last holds at least MIN_CHUNK_BYTES.
        if c.count < 2 || u64::from(c.count) > c.total_len.div_ceil(MIN_CHUNK_BYTES) {
            return Err(invalid("chunk count does not fit the message length"));
        }
        let key = (env.header.sender, c.message_id);
        if !self.pending.contains_key(&key) {
            if self.pending.len() >= MAX_PARTIAL {
                return Err(invalid("too many partial messages"));
            }
            let of_sender = self.pending.keys().filter(|(s, _)| *s == key.0).count();
            if of_sender >= MAX_PARTIAL_PER_SENDER {
                return Err(invalid("too many partial messages from one sender"));
            }
        }
        if self.held + c.data.len() > limits.budget {
            return Err(DecodeError::OverBudget {
                held: self.held,
                budget: limits.budget,
            });
        }
        let p = self.pending.entry(key.clone()).or_insert_with(|| Partial {
            started: now,
            total_len: c.total_len as usize,
            count: c.count,
            pieces: Default::default(),
            bytes: 0,
        });
        if p.total_len != c.total_len as usize || p.count != c.count {
            let p = self.pending.remove(&key).expect("present");
            self.held -= p.bytes;
            return Err(invalid("chunks of one message disagree"));
        }
        if p.pieces.contains_key(&c.index) {
            return Ok(None); // a repeated piece
        }
        if p.bytes + c.data.len() > p.total_len {
            let p = self.pending.remove(&key).expect("present");
            self.held -= p.bytes;
            return Err(invalid("chunks exceed the message length"));
        }
        p.bytes += c.data.len();
        self.held += c.data.len();
        p.pieces.insert(c.index, c.data.into_vec());
        if p.pieces.len() < p.count as usize {
            return Ok(None);
        }
        let p = self.pending.remove(&key).expect("present");
        self.held -= p.bytes;
        if p.bytes != p.total_len {
            return Err(invalid("chunks do not add up to the message length"));
        }
        let mut whole = Vec::with_capacity(p.total_len);
        for piece in p.pieces.into_values() {
            whole.extend_from_slice(&piece);
        }
        Ok(Some(whole))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use armada_core::task::Task;
    use armada_core::wire::{Ack, StatsReply, StatsRequest};
    use std::sync::mpsc;

    fn in_process(run: &str) -> Config {
        let mut c = Config::default();
        c.run.id = run.into();
        c.bus.mode = BusMode::InProcess;
        c.bus.chunk_bytes = 1024;
        c
    }

    #[test]
    fn typed_put_subscribe_query_and_liveliness_in_process() {
        let cfg = in_process("bus-test");
        let metrics = Metrics::new();
        let a = Bus::open(&cfg, "replay", "r0", &metrics).unwrap();
        let b = a.attach(&cfg, "actor", "a0").unwrap();
        let (tx, rx) = mpsc::channel();
        let key = a.keys().acks("a0");
        let _s = b
            .subscribe::<Ack, _>(&key, move |env| tx.send(env).unwrap())
            .unwrap();
        a.put(
            &key,
            3,
            0,
            &Ack {
                task: Task::PushGrasp,
                highest_seq: 11,
            },
        )
        .unwrap();
        let got = rx.recv_timeout(Duration::from_secs(5)).unwrap();
        assert_eq!(got.body.highest_seq, 11);
        assert_eq!(got.header.sender, a.sender_id());
        assert!(a.sender_id().starts_with("r0."));
        assert_ne!(a.sender_id(), b.sender_id());

        // Garbage on the key is counted, not delivered.
        a.put_raw(&key, vec![1, 2, 3]).unwrap();
        std::thread::sleep(Duration::from_millis(100));
        assert!(rx.try_recv().is_err());
        assert_eq!(metrics.rejected_count("malformed"), 1);

        // Query / reply.
        let stats_key = a.keys().stats(Task::PushGrasp);
        let _q = a
            .serve::<StatsRequest, _>(&stats_key, |env, responder| {
                responder.reply(&StatsReply {
                    task: env.body.task,
                    items: 5,
                    inserts: 6,
                    samples: 0,
                    evictions: 1,
                    bytes: 0,
                    senders: Default::default(),
                    priority_updates: 0,
                    stale_priority_updates: 0,
                })
            })
            .unwrap();
        let reply: Envelope<StatsReply> = b
            .query(
                &stats_key,
                &StatsRequest {
                    task: Task::PushGrasp,
                },
                Duration::from_secs(5),
            )
            .unwrap();
        assert_eq!(reply.body.items, 5);
        // Several queries in flight: each reply arrives on its own handle.
        let pending: Vec<PendingReply<StatsReply>> = [Task::PushGrasp, Task::PickPlace]
            .into_iter()
            .map(|task| {
                b.query_start(&stats_key, &StatsRequest { task }, Duration::from_secs(5))
                    .unwrap()
            })
            .collect();
        let tasks: Vec<Task> = pending
            .into_iter()
            .map(|p| p.wait().unwrap().body.task)
            .collect();
        assert_eq!(tasks, [Task::PushGrasp, Task::PickPlace]);

        let alive = a.alive(Duration::from_secs(2)).unwrap();
        assert!(alive.contains(&("replay".into(), "r0".into())), "{alive:?}");
        assert!(alive.contains(&("actor".into(), "a0".into())), "{alive:?}");
    }

    #[test]
    fn large_messages_are_chunked_and_reassembled() {
        let cfg = in_process("chunk-test");
        let metrics = Metrics::new();
        let a = Bus::open(&cfg, "learner", "l0", &metrics).unwrap();
        let (tx, rx) = mpsc::channel();
        let key = a.keys().weights(Task::PushGrasp);
        let _s = a
            .subscribe::<armada_core::wire::WeightsAnnounce, _>(&key, move |env| {
                tx.send(env).unwrap()
            })
            .unwrap();
        let weights: Vec<u8> = (0..10_000u32).map(|i| (i % 251) as u8).collect();
        let msg = armada_core::wire::WeightsAnnounce {
            task: Task::PushGrasp,
            version: 2,
            updates: 9,
            network: "compact".into(),
            weights: serde_bytes::ByteBuf::from(weights.clone()),
        };
        a.put(&key, 0, 2, &msg).unwrap();
        let got = rx.recv_timeout(Duration::from_secs(5)).unwrap();
        assert_eq!(got.body.weights.as_slice(), weights.as_slice());
        assert!(
            metrics
                .render()
                .contains("armada_bus_messages_sent_total{kind=\"weights\"} 1")
        );
    }

    fn chunk(sender: &str, id: u64, index: u32, count: u32, total: u64, n: usize) -> Vec<u8> {
        wire::encode(
            sender,
            0,
            0,
            &Chunk {
                message_id: id,
                index,
                count,
                total_len: total,
                data: vec![index as u8; n].into(),
            },
        )
    }

    fn limits(max: usize, budget: usize) -> Limits {
        Limits {
            max,
            budget,
            timeout: Duration::from_secs(30),
        }
    }

    #[test]
    fn reassembly_checks_counts_lengths_and_its_budget_before_holding_anything() {
        let mut r = Reassembler::new(limits(1 << 20, 8192));
        // u32::MAX pieces for a 4 KiB message: refused, nothing held.
        let e = r.add(&chunk("a.1", 1, 0, u32::MAX, 4096, 16)).unwrap_err();
        assert_eq!(e.reason(), "invalid");
        // Longer than the largest message.
        let e = r.add(&chunk("a.1", 2, 0, 4, 2 << 20, 16)).unwrap_err();
        assert_eq!(e.reason(), "oversized");
        assert_eq!(r.held(), 0);
        // Pieces that add up to more than the message.
        assert_eq!(r.add(&chunk("a.1", 3, 0, 2, 2048, 1500)).unwrap(), None);
        let e = r.add(&chunk("a.1", 3, 1, 2, 2048, 1500)).unwrap_err();
        assert_eq!(e.reason(), "invalid");
        assert_eq!(r.held(), 0, "the refused message's pieces are released");
        // The budget: 8 KiB of pieces at most.
        for id in 10..14 {
            assert_eq!(r.add(&chunk("b.1", id, 0, 4, 8192, 2048)).unwrap(), None);
        }
        assert_eq!(r.held(), 8192);
        let e = r.add(&chunk("c.1", 20, 0, 4, 8192, 2048)).unwrap_err();
        assert_eq!(e.reason(), "over_budget");
        // A whole message still goes through once there is room.
        let mut r = Reassembler::new(limits(1 << 20, 1 << 20));
        assert_eq!(r.add(&chunk("d.1", 1, 1, 2, 2048, 1024)).unwrap(), None);
        let whole = r.add(&chunk("d.1", 1, 0, 2, 2048, 1024)).unwrap().unwrap();
        assert_eq!(&whole[..1024], &[0u8; 1024][..]);
        assert_eq!(&whole[1024..], &[1u8; 1024][..]);
        assert_eq!(r.held(), 0);
    }

    #[test]
    fn one_sender_holds_a_bounded_number_of_partial_messages() {
        let mut r = Reassembler::new(limits(1 << 20, 1 << 30));
        for id in 0..MAX_PARTIAL_PER_SENDER as u64 {
            assert_eq!(r.add(&chunk("e.1", id, 0, 2, 2048, 1024)).unwrap(), None);
        }
        let e = r.add(&chunk("e.1", 99, 0, 2, 2048, 1024)).unwrap_err();
        assert_eq!(e.reason(), "invalid");
        assert_eq!(r.add(&chunk("f.1", 99, 0, 2, 2048, 1024)).unwrap(), None);
    }

    #[test]
    fn two_runs_do_not_mix() {
        let metrics = Metrics::new();
        let a = Bus::open(&in_process("run-a"), "actor", "x", &metrics).unwrap();
        let b = a.attach(&in_process("run-b"), "replay", "y").unwrap();
        let (tx, rx) = mpsc::channel::<()>();
        let _s = b
            .subscribe::<Ack, _>(&b.keys().acks("x"), move |_| tx.send(()).unwrap())
            .unwrap();
        a.put(
            &a.keys().acks("x"),
            0,
            0,
            &Ack {
                task: Task::PushGrasp,
                highest_seq: 1,
            },
        )
        .unwrap();
        assert!(rx.recv_timeout(Duration::from_millis(300)).is_err());
    }

    #[test]
    fn bad_zenoh_settings_are_named() {
        let mut cfg = BusConfig::default();
        cfg.zenoh.insert("mode".into(), "\"flying\"".into());
        let err = zenoh_config(&cfg).unwrap_err();
        assert!(err.to_string().contains("mode"), "{err}");
    }
}
