//! Typed service configuration: the `fibernet serve` flags, each with an
//! environment variable, doubling as the in-process config for tests.

use std::time::Duration;

/// How logs are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines (default).
    #[default]
    Human,
    /// One JSON object per line, for log collectors.
    Json,
}

/// `fibernet serve` options.
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "FIBERNET_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: String,
    /// Database, as a sqlx URL; a SQLite file is created if missing.
    #[arg(
        long,
        env = "FIBERNET_DATABASE_URL",
        default_value = "sqlite://fibernet.db"
    )]
    pub database: String,
    /// Solver workers (jobs run at once). Default: number of CPU cores.
    #[arg(long, env = "FIBERNET_WORKERS")]
    pub workers: Option<usize>,
    /// Memory the jobs may take together, MB. A worker starts a job only
    /// while its estimate (16 MB and 8 KB a node, twice with `interaction`)
    /// and those of the jobs running fit, or when none runs. Default: the
    /// memory available (`MemAvailable`) at each start.
    #[arg(long, env = "FIBERNET_MEMORY_MB")]
    pub memory_mb: Option<u64>,
    /// Wall-time limit per job, seconds; a job over it fails with "time limit exceeded".
    #[arg(long, env = "FIBERNET_JOB_TIME_LIMIT", default_value_t = 3600.0)]
    pub job_time_limit: f64,
    /// On SIGINT/SIGTERM, seconds running jobs may take to finish before they
    /// are stopped and returned to the queue.
    #[arg(long, env = "FIBERNET_SHUTDOWN_GRACE", default_value_t = 5.0)]
    pub shutdown_grace: f64,
    /// Per-request timeout, seconds.
    #[arg(long, env = "FIBERNET_REQUEST_TIMEOUT", default_value_t = 30.0)]
    pub request_timeout: f64,
    /// Largest accepted request body, bytes.
    #[arg(long, env = "FIBERNET_BODY_LIMIT", default_value_t = 4 * 1024 * 1024)]
    pub body_limit: usize,
    /// Log format.
    #[arg(long, env = "FIBERNET_LOG_FORMAT", value_enum, default_value_t = LogFormat::Human)]
    pub log_format: LogFormat,
    /// Serve a job whose spec this build has already solved from that solve
    /// (`false`: solve every job; a client can also ask with `?reuse=false`).
    #[arg(long, env = "FIBERNET_REUSE", default_value_t = true, action = clap::ArgAction::Set)]
    pub reuse: bool,
}

/// Resolved configuration.
#[derive(Debug, Clone)]
pub struct Config {
    pub addr: String,
    pub database_url: String,
    pub workers: usize,
    pub job_time_limit: Duration,
    pub shutdown_grace: Duration,
    pub request_timeout: Duration,
    pub body_limit: usize,
    /// Fallback poll of the queue and of the watching routes, in case a
    /// wake-up is missed (e.g. rows written by another process).
    pub poll_interval: Duration,
    /// Least time between two progress writes of one job.
    pub progress_interval: Duration,
    /// What made this build's numbers ([`crate::build_key`]), stored with
    /// each result; None: unknown, and no result is reused (tests).
    pub build: Option<String>,
    /// Serve jobs from earlier solves of their spec by this build.
    pub reuse: bool,
    /// Memory the jobs may take together, bytes (`--memory-mb`); None: the
    /// memory available at each start.
    pub memory: Option<u64>,
}

impl Config {
    /// Defaults for everything but where to listen and which database.
    pub fn new(addr: impl Into<String>, database_url: impl Into<String>) -> Self {
        Config {
            addr: addr.into(),
            database_url: database_url.into(),
            workers: default_workers(),
            job_time_limit: Duration::from_secs(3600),
            shutdown_grace: Duration::from_secs(5),
            request_timeout: Duration::from_secs(30),
            body_limit: 4 * 1024 * 1024,
            poll_interval: Duration::from_secs(2),
            progress_interval: Duration::from_millis(250),
            build: Some(crate::build_key()),
            reuse: true,
            memory: None,
        }
    }
}

fn default_workers() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

fn secs(v: f64, name: &str) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(v).map_err(|e| anyhow::anyhow!("--{name}: {e}"))
}

impl TryFrom<&ServeArgs> for Config {
    type Error = anyhow::Error;

    fn try_from(a: &ServeArgs) -> anyhow::Result<Config> {
        let mut c = Config::new(a.addr.clone(), a.database.clone());
        if let Some(w) = a.workers {
            anyhow::ensure!(w >= 1, "--workers must be at least 1");
            c.workers = w;
        }
        c.job_time_limit = secs(a.job_time_limit, "job-time-limit")?;
        c.shutdown_grace = secs(a.shutdown_grace, "shutdown-grace")?;
        c.request_timeout = secs(a.request_timeout, "request-timeout")?;
        c.body_limit = a.body_limit;
        c.reuse = a.reuse;
        if let Some(mb) = a.memory_mb {
            anyhow::ensure!(mb >= 1, "--memory-mb must be at least 1");
            c.memory = Some(mb << 20);
        }
        Ok(c)
    }
}
