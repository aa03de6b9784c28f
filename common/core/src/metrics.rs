//! Prometheus metrics: one registry per process and its `/metrics` endpoint.
//!
//! Each role registers its own families on the shared [`Metrics`] registry; names follow
//! Prometheus conventions (`armada_…_total`, `_seconds`, `_bytes`) with bounded labels.
//! The endpoint is a small HTTP/1.1 server on a dedicated thread running a tokio
//! current-thread runtime, so it never competes with physics or training threads.

use crate::wire::MessageKind;
use prometheus::{
    CounterVec, Encoder, GaugeVec, HistogramOpts, HistogramVec, IntCounter, IntCounterVec,
    IntGaugeVec, Opts, Registry, TextEncoder,
};
use std::any::Any;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use thiserror::Error;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

#[derive(Debug, Error)]
pub enum MetricsError {
    #[error("cannot serve metrics on {addr}: {source}")]
    Bind {
        addr: String,
        source: std::io::Error,
    },
    #[error("metrics registration failed: {0}")]
    Register(#[from] prometheus::Error),
}

/// The process-wide registry plus the families every role uses.
#[derive(Clone)]
pub struct Metrics {
    inner: Arc<Inner>,
}

struct Inner {
    registry: Registry,
    /// Families created through the `*_vec` getters, by name, so that every role and
    /// table in one process shares one family per name.
    families: Mutex<HashMap<String, Box<dyn Any + Send + Sync>>>,
    rejected: IntCounterVec,
    /// Per-kind handles, resolved once (the hot path does no label lookup).
    sent: Vec<IntCounter>,
    sent_bytes: Vec<IntCounter>,
    received: Vec<IntCounter>,
}

/// Every message kind, in `MessageKind as usize - 1` order.
const KINDS: [MessageKind; 10] = [
    MessageKind::Transition,
    MessageKind::Ack,
    MessageKind::SampleRequest,
    MessageKind::SampleReply,
    MessageKind::PriorityUpdate,
    MessageKind::Weights,
    MessageKind::Chunk,
    MessageKind::StatsRequest,
    MessageKind::StatsReply,
    MessageKind::WeightsRequest,
];

fn per_kind(vec: &IntCounterVec) -> Vec<IntCounter> {
    KINDS
        .iter()
        .map(|k| vec.with_label_values(&[k.as_str()]))
        .collect()
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

impl Metrics {
    pub fn new() -> Self {
        let registry = Registry::new();
        let rejected = IntCounterVec::new(
            Opts::new(
                "armada_messages_rejected_total",
                "Messages dropped because they failed to decode or validate, by reason.",
            ),
            &["reason"],
        )
        .expect("valid metric");
        let sent = IntCounterVec::new(
            Opts::new(
                "armada_bus_messages_sent_total",
                "Messages published or replied on the bus, by message kind.",
            ),
            &["kind"],
        )
        .expect("valid metric");
        let sent_bytes = IntCounterVec::new(
            Opts::new(
                "armada_bus_sent_bytes_total",
                "Bytes published or replied on the bus, by message kind.",
            ),
            &["kind"],
        )
        .expect("valid metric");
        let received = IntCounterVec::new(
            Opts::new(
                "armada_bus_messages_received_total",
                "Messages received and decoded from the bus, by message kind.",
            ),
            &["kind"],
        )
        .expect("valid metric");
        for c in [&rejected, &sent, &sent_bytes, &received] {
            registry
                .register(Box::new(c.clone()))
                .expect("unique metric");
        }
        // Pre-create the reasons so that a zero reads as zero, not as absent.
        for r in [
            "oversized",
            "malformed",
            "bad_magic",
            "bad_version",
            "wrong_kind",
            "trailing_bytes",
            "invalid",
        ] {
            rejected.with_label_values(&[r]);
        }
        Self {
            inner: Arc::new(Inner {
                registry,
                families: Mutex::new(HashMap::new()),
                rejected,
                sent: per_kind(&sent),
                sent_bytes: per_kind(&sent_bytes),
                received: per_kind(&received),
            }),
        }
    }

    pub fn registry(&self) -> &Registry {
        &self.inner.registry
    }

    /// Registers a collector, ignoring a second registration of the same family
    /// (several roles in one process may ask for it).
    pub fn register<C: prometheus::core::Collector + Clone + 'static>(&self, c: &C) {
        match self.inner.registry.register(Box::new(c.clone())) {
            Ok(()) | Err(prometheus::Error::AlreadyReg) => {}
            Err(e) => tracing::warn!("metric registration failed: {e}"),
        }
    }

    fn family<T, F>(&self, name: &str, make: F) -> T
    where
        T: prometheus::core::Collector + Clone + Send + Sync + 'static,
        F: FnOnce() -> T,
    {
        let mut fams = self
            .inner
            .families
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        if let Some(f) = fams.get(name).and_then(|b| b.downcast_ref::<T>()) {
            return f.clone();
        }
        let f = make();
        self.register(&f);
        fams.insert(name.to_string(), Box::new(f.clone()));
        f
    }

    /// The counter family `name` (created and registered on first use).
    pub fn int_counter_vec(&self, name: &str, help: &str, labels: &[&str]) -> IntCounterVec {
        self.family(name, || {
            IntCounterVec::new(Opts::new(name, help), labels).expect("valid metric")
        })
    }

    /// The float counter family `name` (for seconds).
    pub fn counter_vec(&self, name: &str, help: &str, labels: &[&str]) -> CounterVec {
        self.family(name, || {
            CounterVec::new(Opts::new(name, help), labels).expect("valid metric")
        })
    }

    /// The integer gauge family `name`.
    pub fn int_gauge_vec(&self, name: &str, help: &str, labels: &[&str]) -> IntGaugeVec {
        self.family(name, || {
            IntGaugeVec::new(Opts::new(name, help), labels).expect("valid metric")
        })
    }

    /// The float gauge family `name`.
    pub fn gauge_vec(&self, name: &str, help: &str, labels: &[&str]) -> GaugeVec {
        self.family(name, || {
            GaugeVec::new(Opts::new(name, help), labels).expect("valid metric")
        })
    }

    /// The histogram family `name` with `buckets`.
    pub fn histogram_vec(
        &self,
        name: &str,
        help: &str,
        labels: &[&str],
        buckets: Vec<f64>,
    ) -> HistogramVec {
        self.family(name, || {
            HistogramVec::new(HistogramOpts::new(name, help).buckets(buckets), labels)
                .expect("valid metric")
        })
    }

    pub fn rejected(&self, reason: &str) {
        self.inner.rejected.with_label_values(&[reason]).inc();
    }
    pub fn rejected_count(&self, reason: &str) -> u64 {
        self.inner.rejected.with_label_values(&[reason]).get()
    }
    pub fn sent(&self, kind: MessageKind, bytes: usize) {
        let i = kind as usize - 1;
        self.inner.sent[i].inc();
        self.inner.sent_bytes[i].inc_by(bytes as u64);
    }
    pub fn received(&self, kind: MessageKind) {
        self.inner.received[kind as usize - 1].inc();
    }

    /// The registry in the Prometheus text exposition format.
    pub fn render(&self) -> String {
        let mut buf = Vec::new();
        TextEncoder::new()
            .encode(&self.inner.registry.gather(), &mut buf)
            .expect("text encoding of gathered metrics");
        String::from_utf8(buf).expect("prometheus text is UTF-8")
    }

    /// Serves `/metrics` on `addr` from a background thread; returns the bound address
    /// (useful with port 0).
    pub fn serve(&self, addr: &str) -> Result<SocketAddr, MetricsError> {
        let std_listener =
            std::net::TcpListener::bind(addr).map_err(|source| MetricsError::Bind {
                addr: addr.into(),
                source,
            })?;
        std_listener
            .set_nonblocking(true)
            .map_err(|source| MetricsError::Bind {
                addr: addr.into(),
                source,
            })?;
        let bound = std_listener
            .local_addr()
            .map_err(|source| MetricsError::Bind {
                addr: addr.into(),
                source,
            })?;
        let me = self.clone();
        std::thread::Builder::new()
            .name("metrics-http".into())
            .spawn(move || {
                let rt = match tokio::runtime::Builder::new_current_thread()
                    .enable_io()
                    .enable_time()
                    .build()
                {
                    Ok(rt) => rt,
                    Err(e) => {
                        tracing::error!("metrics runtime: {e}");
                        return;
                    }
                };
                rt.block_on(async move {
                    let listener = match tokio::net::TcpListener::from_std(std_listener) {
                        Ok(l) => l,
                        Err(e) => {
                            tracing::error!("metrics listener: {e}");
                            return;
                        }
                    };
                    loop {
                        let Ok((stream, _)) = listener.accept().await else {
                            continue;
                        };
                        let m = me.clone();
                        tokio::spawn(async move {
                            let _ = tokio::time::timeout(
                                std::time::Duration::from_secs(10),
                                handle(stream, m),
                            )
                            .await;
                        });
                    }
                });
            })
            .map_err(|source| MetricsError::Bind {
                addr: addr.into(),
                source,
            })?;
        Ok(bound)
    }
}

async fn handle(mut stream: tokio::net::TcpStream, metrics: Metrics) -> std::io::Result<()> {
    let mut buf = vec![0u8; 8192];
    let mut len = 0;
    // Read until the end of the request head (or the buffer is full).
    loop {
        let n = stream.read(&mut buf[len..]).await?;
        if n == 0 {
            break;
        }
        len += n;
        if buf[..len].windows(4).any(|w| w == b"\r\n\r\n") || len == buf.len() {
            break;
        }
    }
    let head = String::from_utf8_lossy(&buf[..len]);
    let mut parts = head.split_whitespace();
    let (method, path) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
    let (status, ctype, body) = match (method, path.split('?').next().unwrap_or("")) {
        ("GET", "/metrics") => (
            "200 OK",
            "text/plain; version=0.0.4; charset=utf-8",
            metrics.render(),
        ),
        ("GET", "/") => (
            "200 OK",
            "text/html; charset=utf-8",
            "<html><body><a href=\"/metrics\">/metrics</a></body></html>\n".to_string(),
        ),
        ("GET", _) => ("404 Not Found", "text/plain", "not found\n".to_string()),
        _ => (
            "405 Method Not Allowed",
            "text/plain",
            "only GET\n".to_string(),
        ),
    };
    let resp = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    stream.write_all(resp.as_bytes()).await?;
    stream.write_all(body.as_bytes()).await?;
    stream.shutdown().await
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Read, Write};

    #[test]
    fn serves_the_text_format() {
        let m = Metrics::new();
        m.rejected("malformed");
        let addr = m.serve("127.0.0.1:0").unwrap();
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        s.write_all(b"GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n")
            .unwrap();
        let mut out = String::new();
        s.read_to_string(&mut out).unwrap();
        assert!(out.starts_with("HTTP/1.1 200 OK"), "{out}");
        assert!(
            out.contains("armada_messages_rejected_total{reason=\"malformed\"} 1"),
            "{out}"
        );
    }

    #[test]
    fn bind_errors_name_the_address() {
        let m = Metrics::new();
        let err = m.serve("256.0.0.1:1").unwrap_err();
        assert!(err.to_string().contains("256.0.0.1:1"));
    }
}
