//! The HTTP job service (`fibernet serve`): axum routes over a SQLite queue
//! and a pool of solver workers. The core stays synchronous and I/O-free;
//! this module converts between its types and the wire at the edge.
//!
//! Life of a job: `POST /v1/jobs` validates and inserts a `queued` row, then
//! answers `202`; a worker claims the oldest queued row (`running`), runs
//! `scene::run` on the blocking pool with an observer that persists progress
//! and can stop the solve (cancel, time limit, shutdown), and stores the
//! result documents in the same transaction that marks it `succeeded`.
//! A job whose canonical spec this build has already solved is instead
//! marked `succeeded` at once, serving that solve's documents (`db::reuse`:
//! same spec, same build => same numbers; `?reuse=false` opts out).

pub mod config;
pub mod db;
pub mod documents;
pub mod error;
pub mod openapi;
pub mod pictures;
pub mod routes;
pub mod worker;

use std::collections::HashMap;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::extract::DefaultBodyLimit;
use axum::http::{header, HeaderName, Method, Request, StatusCode};
use axum::response::Response;
use axum::Router;
use sqlx::SqlitePool;
use tokio::net::TcpListener;
use tokio::sync::{watch, Notify};
use tower::ServiceBuilder;
use tower_http::compression::CompressionLayer;
use tower_http::cors::{Any, CorsLayer};
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::TraceLayer;

pub use config::{Config, LogFormat, ServeArgs};

/// State shared by handlers and workers.
pub struct Shared {
    pub pool: SqlitePool,
    pub config: Config,
    /// Wakes an idle worker when a job is submitted.
    pub notify: Notify,
    /// Cancel flags of the jobs running in this process.
    pub running: Mutex<HashMap<String, Arc<AtomicBool>>>,
    /// Set after the shutdown grace period: every running solve stops and
    /// its job returns to the queue.
    pub abort: Arc<AtomicBool>,
    /// When this process started serving (RFC 3339, UTC).
    pub started_at: String,
    /// Memory estimates of the jobs running or about to be claimed, bytes
    /// (`worker::reserve`).
    pub reserved: std::sync::atomic::AtomicU64,
    /// Bumped after each write that changes a job or a sweep other than
    /// its progress (claimed, ended, cancelled, served, submitted,
    /// deleted): the watching routes (`routes::watch`) wake on it instead
    /// of polling.
    pub changes: watch::Sender<u64>,
    /// Bumped after each progress write of a running job or sweep.
    pub progress: watch::Sender<u64>,
    /// True once shutdown has begun: workers stop claiming and event
    /// streams end (the server's graceful stop waits for open streams).
    pub stopping: watch::Sender<bool>,
}

impl Shared {
    /// The build whose earlier results a job may be served from, if reuse
    /// is on and the build is known.
    pub fn reuse_key(&self) -> Option<&str> {
        self.config.build.as_deref().filter(|_| self.config.reuse)
    }

    /// The memory the jobs may take together, bytes: `--memory-mb`, or the
    /// memory available now; None where neither is known.
    pub fn memory_budget(&self) -> Option<u64> {
        self.config.memory.or_else(crate::pair::available_memory)
    }

    /// Wakes the routes watching jobs and sweeps: call after a row changed.
    pub fn changed(&self) {
        self.changes.send_modify(|n| *n = n.wrapping_add(1));
    }

    /// Wakes the routes watching running jobs' and sweeps' progress.
    pub fn progressed(&self) {
        self.progress.send_modify(|n| *n = n.wrapping_add(1));
    }
}

/// After a submission's row is stored: `serve` (a job's or a sweep's
/// reuse, giving the source it was served from) runs off the request, so
/// the answer says `queued`, as it was, and a poll then finds it
/// succeeded; a worker is woken only when nothing served it.
pub fn serve_or_wake(
    st: &AppState,
    what: &'static str,
    id: String,
    serve: impl Future<Output = Result<Option<String>, sqlx::Error>> + Send + 'static,
) {
    let st = st.clone();
    tokio::spawn(async move {
        match serve.await {
            Ok(Some(from)) => {
                tracing::info!(what, id = %id, from = %from, "served from an earlier solve");
                st.changed();
            }
            Ok(None) => st.notify.notify_one(),
            Err(e) => {
                tracing::warn!(what, id = %id, error = %e, "cannot look for an earlier solve");
                st.notify.notify_one();
            }
        }
    });
}

/// The handlers' `State`.
pub type AppState = Arc<Shared>;

const REQUEST_ID: HeaderName = HeaderName::from_static("x-request-id");
const USER: HeaderName = HeaderName::from_static(routes::jobs::USER_HEADER);

/// The router with every layer, for a given state.
pub fn router(state: AppState) -> Router {
    let cfg = &state.config;
    let cors = CorsLayer::new()
        .allow_origin(Any)
        .allow_methods([Method::GET, Method::POST])
        .allow_headers([header::CONTENT_TYPE, header::ACCEPT, REQUEST_ID, USER])
        .expose_headers([header::LOCATION, REQUEST_ID]);
    let trace = TraceLayer::new_for_http().make_span_with(|req: &Request<_>| {
        let rid = req
            .headers()
            .get(REQUEST_ID)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("-");
        tracing::info_span!("request", method = %req.method(), uri = %req.uri(), request_id = %rid)
    })
    // One line per response (status, latency) at the default level.
    .on_response(tower_http::trace::DefaultOnResponse::new().level(tracing::Level::INFO));
    // Router::layer turns each layer's response back into an axum Response,
    // so `error_shape` can sit directly outside the timeout and body limit.
    let outer = ServiceBuilder::new()
        .layer(SetRequestIdLayer::new(REQUEST_ID, MakeRequestUuid))
        .layer(trace)
        .layer(PropagateRequestIdLayer::new(REQUEST_ID))
        .layer(cors)
        .layer(CompressionLayer::new());
    routes::router()
        .layer(DefaultBodyLimit::max(cfg.body_limit))
        .layer(RequestBodyLimitLayer::new(cfg.body_limit))
        .layer(TimeoutLayer::with_status_code(
            StatusCode::REQUEST_TIMEOUT,
            cfg.request_timeout,
        ))
        .layer(axum::middleware::map_response(error_shape))
        .layer(outer)
        .with_state(state)
}

/// Rewrites any error response that is not already JSON (405 from routing,
/// 408 from the timeout, 413 from the body limit) into the error document.
async fn error_shape(resp: Response) -> Response {
    let status = resp.status();
    if !(status.is_client_error() || status.is_server_error()) {
        return resp;
    }
    let is_json = resp
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if is_json {
        return resp;
    }
    let message = status
        .canonical_reason()
        .unwrap_or("error")
        .to_ascii_lowercase();
    let mut new = error::error_response(status, error::code_for_status(status), message, None);
    // Keep headers such as `Allow` on a 405.
    for (k, v) in resp.headers() {
        if k != header::CONTENT_TYPE && k != header::CONTENT_LENGTH {
            new.headers_mut().insert(k.clone(), v.clone());
        }
    }
    new
}

/// A built service: database migrated and recovered, socket bound.
pub struct App {
    listener: TcpListener,
    state: AppState,
}

impl App {
    pub async fn build(config: Config) -> anyhow::Result<App> {
        let pool = db::connect(&config.database_url).await?;
        let (requeued, cancelled) = db::recover(&pool).await?;
        routes::sweeps::recover(&pool).await?;
        if requeued + cancelled > 0 {
            tracing::warn!(
                requeued,
                cancelled,
                "recovered jobs left running by a previous process"
            );
        }
        match (&config.build, config.reuse) {
            (Some(b), true) => {
                tracing::info!(build = %b, "jobs already solved by this build are served from their results")
            }
            (None, true) => tracing::info!("result reuse is off: no build key"),
            (_, false) => tracing::info!("result reuse is off (--reuse false)"),
        }
        let listener = TcpListener::bind(&config.addr).await?;
        let state = Arc::new(Shared {
            pool,
            config,
            notify: Notify::new(),
            running: Mutex::new(HashMap::new()),
            abort: Arc::new(AtomicBool::new(false)),
            started_at: db::now(),
            reserved: std::sync::atomic::AtomicU64::new(0),
            changes: watch::channel(0).0,
            progress: watch::channel(0).0,
            stopping: watch::channel(false).0,
        });
        Ok(App { listener, state })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.listener.local_addr().expect("bound socket")
    }

    pub fn state(&self) -> AppState {
        self.state.clone()
    }

    /// Serves until `shutdown` resolves, then stops claiming jobs, gives the
    /// running ones `shutdown_grace` to finish, stops the rest (they return
    /// to the queue) and waits for in-flight requests.
    pub async fn run(
        self,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) -> anyhow::Result<()> {
        let App { listener, state } = self;
        let stop_rx = state.stopping.subscribe();
        let mut workers = tokio::task::JoinSet::new();
        for i in 0..state.config.workers {
            workers.spawn(worker::worker_loop(i, state.clone(), stop_rx.clone()));
        }
        let mut http_stop = stop_rx.clone();
        let server =
            axum::serve(listener, router(state.clone())).with_graceful_shutdown(async move {
                let _ = http_stop.wait_for(|s| *s).await;
            });
        let server = tokio::spawn(async move { server.await });
        tracing::info!(workers = state.config.workers, "fibernet service ready");

        shutdown.await;
        tracing::info!("shutting down: no new jobs are taken");
        state.stopping.send_replace(true);
        let drained = tokio::time::timeout(state.config.shutdown_grace, async {
            while workers.join_next().await.is_some() {}
        })
        .await;
        if drained.is_err() {
            tracing::info!("grace period over: stopping running jobs, returning them to the queue");
            state.abort.store(true, Ordering::Relaxed);
            while workers.join_next().await.is_some() {}
        }
        server.await??;
        state.pool.close().await;
        Ok(())
    }
}

/// Resolves on SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = terminate => {},
    }
}

/// Sets up logging: human-readable by default, JSON lines on request;
/// `RUST_LOG` overrides the default level.
pub fn init_tracing(format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| "info,tower_http=info,sqlx=warn".into());
    let builder = tracing_subscriber::fmt().with_env_filter(filter);
    let _ = match format {
        LogFormat::Human => builder.try_init(),
        LogFormat::Json => builder.json().try_init(),
    };
}

/// `fibernet serve`: returns the process exit code.
pub fn serve(args: &ServeArgs) -> i32 {
    init_tracing(args.log_format);
    // Jobs of a study (and repeated scenes) share symbolic factorisations.
    crate::sparse::shared::share_symbolic(true);
    let config = match Config::try_from(args) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return 2;
        }
    };
    let rt = match tokio::runtime::Runtime::new() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the runtime: {e}");
            return 1;
        }
    };
    let res = rt.block_on(async move {
        let app = App::build(config).await?;
        tracing::info!(addr = %app.local_addr(), "listening");
        app.run(shutdown_signal()).await
    });
    // Blocking solves have been stopped by now; don't wait on stragglers.
    rt.shutdown_timeout(Duration::from_secs(1));
    match res {
        Ok(()) => 0,
        Err(e) => {
            tracing::error!(error = %e, "service failed");
            eprintln!("error: {e:#}");
            1
        }
    }
}
