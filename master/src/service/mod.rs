//! The master's network face: `kinevo.v1.WorkQueue`, `kinevo.v1.Monitor`, `grpc.health.v1.Health`
//! and server reflection (v1 and v1alpha) on one port. Handlers only convert protobuf ↔ domain
//! types and call the [`Run`](crate::run::Run) behind a [`MasterHandle`]; the lock is never held
//! across `.await`.

mod convert;
mod incoming;
pub(crate) mod metrics_endpoint;
mod monitor;
mod status;
mod work_queue;

use std::future::Future;
use std::time::Duration;

use kinevo_proto::auth::{RequireToken, Token};
use kinevo_proto::v1::{monitor_server::MonitorServer, work_queue_server::WorkQueueServer};
use tokio::net::TcpListener;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Identity, ServerTlsConfig};

// The handle lives in its own module; handlers and callers also find it here.
pub use crate::handle::MasterHandle;
pub(crate) use incoming::connection_shares;
pub use monitor::MonitorService;
pub use work_queue::{HELLO_DEADLINE, MAX_SESSIONS, WorkQueueService};

/// Concurrent HTTP/2 streams a client may open on one connection.
pub const MAX_STREAMS_PER_CONNECTION: u32 = 32;

/// Largest request accepted: a report of 64 trials is a few kilobytes, so anything near this
/// is abuse, refused before it is decoded.
pub const MAX_REQUEST_BYTES: usize = 1 << 20;

/// How the service treats its clients; none of it changes a run's results.
#[derive(Clone, Debug)]
pub struct ServiceConfig {
    /// A `WatchGenerations` client that takes no message for this long is cut off, so a stalled
    /// reader holds no task and no buffer for ever.
    pub stalled_stream: Duration,
    /// HTTP/2 pings on idle connections; a peer that does not answer within
    /// `keepalive_timeout` is disconnected (a crashed node leaves no half-open connection).
    pub keepalive_interval: Duration,
    pub keepalive_timeout: Duration,
    /// On shutdown, open calls get this long to finish; then their connections are dropped (a
    /// client that stopped reading would otherwise hold the master up for ever).
    pub shutdown_grace: Duration,
    /// Workers and monitors must present this token; health and reflection stay open (probes
    /// send none).
    pub token: Option<Token>,
    /// Serve TLS with this certificate chain and key (PEM) instead of plaintext.
    pub tls: Option<TlsIdentity>,
    /// Connections held at once (fewer if the descriptor limit is lower); further clients wait
    /// in the listen backlog.
    pub max_connections: usize,
    /// A new connection that sends nothing for this long is closed (it holds a descriptor).
    pub handshake_timeout: Duration,
    /// A `WorkQueue/Session` stream that has not said hello within this long is closed.
    pub hello_deadline: Duration,
    /// Sessions held at once over every connection (those waiting for their hello included);
    /// one more is refused with RESOURCE_EXHAUSTED.
    pub max_sessions: usize,
    /// The build every worker must run (`kinevo --version`): results are the same bit for bit
    /// only with one build on every node. A worker of another is refused with
    /// FAILED_PRECONDITION. `None` accepts any build (an embedding program's own workers).
    pub build: Option<String>,
    /// Take workers of other builds anyway, with a warning (`--allow-mixed-builds`).
    pub allow_mixed_builds: bool,
}

/// A server certificate chain and its private key, PEM-encoded.
#[derive(Clone)]
pub struct TlsIdentity {
    pub cert_pem: Vec<u8>,
    pub key_pem: Vec<u8>,
}

impl std::fmt::Debug for TlsIdentity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("TlsIdentity(…)")
    }
}

impl Default for ServiceConfig {
    fn default() -> Self {
        ServiceConfig {
            stalled_stream: Duration::from_secs(60),
            keepalive_interval: Duration::from_secs(30),
            keepalive_timeout: Duration::from_secs(20),
            shutdown_grace: Duration::from_secs(5),
            token: None,
            tls: None,
            max_connections: 4096,
            handshake_timeout: Duration::from_secs(10),
            hello_deadline: HELLO_DEADLINE,
            max_sessions: MAX_SESSIONS,
            build: None,
            allow_mixed_builds: false,
        }
    }
}

/// Serves every service of the master on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    handle: MasterHandle,
    config: ServiceConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), tonic::transport::Error> {
    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<WorkQueueServer<WorkQueueService>>()
        .await;
    health_reporter
        .set_serving::<MonitorServer<MonitorService>>()
        .await;
    let reflection = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(kinevo_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection_v1 = reflection()
        .build_v1()
        .expect("kinevo's own descriptors are valid");
    let reflection_v1alpha = reflection()
        .build_v1alpha()
        .expect("kinevo's own descriptors are valid");
    let auth = RequireToken(config.token.clone());
    let work_queue = InterceptedService::new(
        WorkQueueServer::new(WorkQueueService::configured(handle.clone(), &config))
            .max_decoding_message_size(MAX_REQUEST_BYTES),
        auth.clone(),
    );
    let monitor = InterceptedService::new(
        MonitorServer::new(MonitorService::new(handle, config.stalled_stream))
            .max_decoding_message_size(MAX_REQUEST_BYTES),
        auth,
    );
    let mut server = tonic::transport::Server::builder();
    if let Some(tls) = &config.tls {
        let identity = Identity::from_pem(&tls.cert_pem, &tls.key_pem);
        server = server.tls_config(ServerTlsConfig::new().identity(identity))?;
    }
    server
        // A worker holds one session stream and makes one call at a time; a monitor watches a
        // stream or two. Far more streams on one connection are someone else.
        .max_concurrent_streams(Some(MAX_STREAMS_PER_CONNECTION))
        .http2_keepalive_interval(Some(config.keepalive_interval))
        .http2_keepalive_timeout(Some(config.keepalive_timeout))
        .add_service(health)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(work_queue)
        .add_service(monitor)
        .serve_with_incoming_shutdown(
            incoming::incoming(
                listener,
                incoming::connection_shares(config.max_connections).grpc,
                config.handshake_timeout,
            ),
            shutdown,
        )
        .await
}
