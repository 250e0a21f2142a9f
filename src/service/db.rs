//! SQLite storage: connection set-up, migrations, and every query the
//! service runs (runtime-checked `sqlx::query`, so no offline data is needed).

use std::str::FromStr;
use std::time::Duration;

use chrono::{DateTime, Utc};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Row, SqlitePool};

/// Timestamps are stored as fixed-width RFC 3339 UTC text, so text order is
/// time order and `created_after`/`created_before` filters are plain `<`/`>`.
pub fn timestamp(t: DateTime<Utc>) -> String {
    t.format("%Y-%m-%dT%H:%M:%S%.6fZ").to_string()
}

pub fn now() -> String {
    timestamp(Utc::now())
}

/// Opens (creating if missing) and migrates the database.
pub async fn connect(url: &str) -> anyhow::Result<SqlitePool> {
    let opts = SqliteConnectOptions::from_str(url)?
        .create_if_missing(true)
        .journal_mode(SqliteJournalMode::Wal)
        // WAL + NORMAL is durable across process crashes (the kill test).
        .synchronous(SqliteSynchronous::Normal)
        .busy_timeout(Duration::from_secs(10))
        .foreign_keys(true);
    let pool = SqlitePoolOptions::new()
        .max_connections(8)
        .connect_with(opts)
        .await?;
    sqlx::migrate!().run(&pool).await?;
    Ok(pool)
}

/// A job row as stored.
#[derive(Debug, Clone)]
pub struct JobRow {
    pub seq: i64,
    pub id: String,
    pub spec: String,
    pub spec_hash: String,
    pub status: String,
    pub progress: Option<String>,
    pub cancel_requested: bool,
    pub attempts: i64,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    pub error: Option<String>,
    pub code_version: String,
}

const JOB_COLUMNS: &str =
    "seq, id, spec, spec_hash, status, progress, cancel_requested, attempts, \
     created_at, started_at, finished_at, error, code_version";

fn job_from_row(r: &sqlx::sqlite::SqliteRow) -> Result<JobRow, sqlx::Error> {
    Ok(JobRow {
        seq: r.try_get("seq")?,
        id: r.try_get("id")?,
        spec: r.try_get("spec")?,
        spec_hash: r.try_get("spec_hash")?,
        status: r.try_get("status")?,
        progress: r.try_get("progress")?,
        cancel_requested: r.try_get::<i64, _>("cancel_requested")? != 0,
        attempts: r.try_get("attempts")?,
        created_at: r.try_get("created_at")?,
        started_at: r.try_get("started_at")?,
        finished_at: r.try_get("finished_at")?,
        error: r.try_get("error")?,
        code_version: r.try_get("code_version")?,
    })
}

pub async fn insert_job(
    pool: &SqlitePool,
    id: &str,
    spec: &str,
    spec_hash: &str,
) -> Result<JobRow, sqlx::Error> {
    let sql = format!(
        "INSERT INTO jobs (id, spec, spec_hash, status, created_at, code_version) \
         VALUES (?, ?, ?, 'queued', ?, ?) RETURNING {JOB_COLUMNS}"
    );
    let row = sqlx::query(&sql)
        .bind(id)
        .bind(spec)
        .bind(spec_hash)
        .bind(now())
        .bind(crate::VERSION)
        .fetch_one(pool)
        .await?;
    job_from_row(&row)
}

pub async fn get_job(pool: &SqlitePool, id: &str) -> Result<Option<JobRow>, sqlx::Error> {
    let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?");
    let row = sqlx::query(&sql).bind(id).fetch_optional(pool).await?;
    row.as_ref().map(job_from_row).transpose()
}

/// Filters of the job list.
#[derive(Debug, Default)]
pub struct ListFilter {
    pub status: Option<String>,
    pub created_after: Option<String>,
    pub created_before: Option<String>,
    /// Only jobs older (smaller seq) than this.
    pub before_seq: Option<i64>,
    pub limit: i64,
}

/// Newest first.
pub async fn list_jobs(pool: &SqlitePool, f: &ListFilter) -> Result<Vec<JobRow>, sqlx::Error> {
    let sql = format!(
        "SELECT {JOB_COLUMNS} FROM jobs \
         WHERE (?1 IS NULL OR status = ?1) \
           AND (?2 IS NULL OR created_at > ?2) \
           AND (?3 IS NULL OR created_at < ?3) \
           AND (?4 IS NULL OR seq < ?4) \
         ORDER BY seq DESC LIMIT ?5"
    );
    let rows = sqlx::query(&sql)
        .bind(&f.status)
        .bind(&f.created_after)
        .bind(&f.created_before)
        .bind(f.before_seq)
        .bind(f.limit)
        .fetch_all(pool)
        .await?;
    rows.iter().map(job_from_row).collect()
}

/// Atomically takes the oldest queued job (FIFO). SQLite runs one writer at
/// a time, so the guarded UPDATE cannot hand one job to two workers.
pub async fn claim_next(pool: &SqlitePool) -> Result<Option<JobRow>, sqlx::Error> {
    let sql = format!(
        "UPDATE jobs SET status = 'running', started_at = ?, attempts = attempts + 1, progress = NULL \
         WHERE seq = (SELECT seq FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT 1) \
           AND status = 'queued' \
         RETURNING {JOB_COLUMNS}"
    );
    let row = sqlx::query(&sql).bind(now()).fetch_optional(pool).await?;
    row.as_ref().map(job_from_row).transpose()
}

pub async fn set_progress(pool: &SqlitePool, id: &str, progress: &str) -> Result<(), sqlx::Error> {
    sqlx::query("UPDATE jobs SET progress = ? WHERE id = ? AND status = 'running'")
        .bind(progress)
        .bind(id)
        .execute(pool)
        .await?;
    Ok(())
}

/// Stores the documents and marks the job succeeded, in one transaction so
/// a crash never leaves a succeeded job without its result.
pub async fn finish_succeeded(
    pool: &SqlitePool,
    id: &str,
    result: &str,
    strains: &str,
    clusters: &str,
    progress: Option<&str>,
    interaction: Option<&Interaction>,
) -> Result<(), sqlx::Error> {
    let mut tx = pool.begin().await?;
    sqlx::query(
        "INSERT OR REPLACE INTO results (job_id, result, strains, clusters) VALUES (?, ?, ?, ?)",
    )
    .bind(id)
    .bind(result)
    .bind(strains)
    .bind(clusters)
    .execute(&mut *tx)
    .await?;
    if let Some(i) = interaction {
        sqlx::query(
            "INSERT OR REPLACE INTO interactions (job_id, size, p, kappa_tilde, seed, d_x, d_y, distance, \
             orientation, e_int, dn_tensile, dn_compressive, dd, created_at) \
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(id)
        .bind(i.size)
        .bind(i.p)
        .bind(i.kappa_tilde)
        .bind(i.seed)
        .bind(i.d_x)
        .bind(i.d_y)
        .bind(i.distance)
        .bind(i.orientation)
        .bind(i.e_int)
        .bind(i.dn_tensile)
        .bind(i.dn_compressive)
        .bind(i.dd)
        .bind(now())
        .execute(&mut *tx)
        .await?;
    }
    sqlx::query(
        "UPDATE jobs SET status = 'succeeded', finished_at = ?, progress = COALESCE(?, progress) \
         WHERE id = ? AND status = 'running'",
    )
    .bind(now())
    .bind(progress)
    .bind(id)
    .execute(&mut *tx)
    .await?;
    tx.commit().await
}

/// Ends a running job as `failed` or `cancelled`.
pub async fn finish_other(
    pool: &SqlitePool,
    id: &str,
    status: &str,
    error: Option<&str>,
) -> Result<(), sqlx::Error> {
    sqlx::query(
        "UPDATE jobs SET status = ?, finished_at = ?, error = ? WHERE id = ? AND status = 'running'",
    )
    .bind(status)
    .bind(now())
    .bind(error)
    .bind(id)
    .execute(pool)
    .await?;
    Ok(())
}

/// Puts a running job back in the queue (shutdown); it keeps its place,
/// since FIFO order is by `seq`.
pub async fn requeue(pool: &SqlitePool, id: &str) -> Result<(), sqlx::Error> {
    sqlx::query(
        "UPDATE jobs SET status = 'queued', started_at = NULL, progress = NULL \
         WHERE id = ? AND status = 'running'",
    )
    .bind(id)
    .execute(pool)
    .await?;
    Ok(())
}

/// Start-up recovery: jobs left `running` by a crash go back to the queue,
/// except those whose cancellation was already asked for.
pub async fn recover(pool: &SqlitePool) -> Result<(u64, u64), sqlx::Error> {
    let cancelled = sqlx::query(
        "UPDATE jobs SET status = 'cancelled', finished_at = ? \
         WHERE status = 'running' AND cancel_requested = 1",
    )
    .bind(now())
    .execute(pool)
    .await?
    .rows_affected();
    let requeued = sqlx::query(
        "UPDATE jobs SET status = 'queued', started_at = NULL, progress = NULL WHERE status = 'running'",
    )
    .execute(pool)
    .await?
    .rows_affected();
    Ok((requeued, cancelled))
}

/// Cancels a queued job at once. Returns the row if it was queued.
pub async fn cancel_queued(pool: &SqlitePool, id: &str) -> Result<Option<JobRow>, sqlx::Error> {
    let sql = format!(
        "UPDATE jobs SET status = 'cancelled', cancel_requested = 1, finished_at = ? \
         WHERE id = ? AND status = 'queued' RETURNING {JOB_COLUMNS}"
    );
    let row = sqlx::query(&sql)
        .bind(now())
        .bind(id)
        .fetch_optional(pool)
        .await?;
    row.as_ref().map(job_from_row).transpose()
}

/// Records a cancellation request for a running job. Returns the row if it was running.
pub async fn request_cancel_running(
    pool: &SqlitePool,
    id: &str,
) -> Result<Option<JobRow>, sqlx::Error> {
    let sql = format!(
        "UPDATE jobs SET cancel_requested = 1 WHERE id = ? AND status = 'running' RETURNING {JOB_COLUMNS}"
    );
    let row = sqlx::query(&sql).bind(id).fetch_optional(pool).await?;
    row.as_ref().map(job_from_row).transpose()
}

pub async fn cancel_requested(pool: &SqlitePool, id: &str) -> Result<bool, sqlx::Error> {
    let v: Option<i64> = sqlx::query_scalar("SELECT cancel_requested FROM jobs WHERE id = ?")
        .bind(id)
        .fetch_optional(pool)
        .await?;
    Ok(v.unwrap_or(0) != 0)
}

/// Which stored document of a result.
#[derive(Debug, Clone, Copy)]
pub enum Document {
    Result,
    Strains,
    Clusters,
}

pub async fn get_document(
    pool: &SqlitePool,
    id: &str,
    doc: Document,
) -> Result<Option<String>, sqlx::Error> {
    let col = match doc {
        Document::Result => "result",
        Document::Strains => "strains",
        Document::Clusters => "clusters",
    };
    let sql = format!("SELECT {col} FROM results WHERE job_id = ?");
    sqlx::query_scalar(&sql).bind(id).fetch_optional(pool).await
}

/// One interaction row.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct Interaction {
    pub job_id: String,
    pub size: i64,
    pub p: f64,
    pub kappa_tilde: f64,
    pub seed: i64,
    /// Separation of the dipole centres (minimum image), units of r0.
    pub d_x: Option<f64>,
    pub d_y: Option<f64>,
    pub distance: Option<f64>,
    /// Axis of dipole 1, degrees from the x axis.
    pub orientation: Option<f64>,
    /// `interaction.energy`.
    pub e_int: Option<f64>,
    /// `interaction.delta_n.tensile`.
    pub dn_tensile: Option<f64>,
    /// `interaction.delta_n.compressive`.
    pub dn_compressive: Option<f64>,
    /// `interaction.delta_d`.
    pub dd: Option<f64>,
    pub created_at: String,
}

pub async fn list_interactions(
    pool: &SqlitePool,
    p: Option<f64>,
    kappa_tilde: Option<f64>,
    seed: Option<i64>,
    limit: i64,
) -> Result<Vec<Interaction>, sqlx::Error> {
    // Floats compare with a relative tolerance: `0.6` typed in a URL and
    // `0.6` parsed from a spec are the same double, but be lenient anyway.
    let rows = sqlx::query(
        "SELECT * FROM interactions \
         WHERE (?1 IS NULL OR abs(p - ?1) <= 1e-12 * max(1.0, abs(?1))) \
           AND (?2 IS NULL OR abs(kappa_tilde - ?2) <= 1e-9 * abs(?2)) \
           AND (?3 IS NULL OR seed = ?3) \
         ORDER BY created_at, job_id LIMIT ?4",
    )
    .bind(p)
    .bind(kappa_tilde)
    .bind(seed)
    .bind(limit)
    .fetch_all(pool)
    .await?;
    rows.iter()
        .map(|r| {
            Ok(Interaction {
                job_id: r.try_get("job_id")?,
                size: r.try_get("size")?,
                p: r.try_get("p")?,
                kappa_tilde: r.try_get("kappa_tilde")?,
                seed: r.try_get("seed")?,
                d_x: r.try_get("d_x")?,
                d_y: r.try_get("d_y")?,
                distance: r.try_get("distance")?,
                orientation: r.try_get("orientation")?,
                e_int: r.try_get("e_int")?,
                dn_tensile: r.try_get("dn_tensile")?,
                dn_compressive: r.try_get("dn_compressive")?,
                dd: r.try_get("dd")?,
                created_at: r.try_get("created_at")?,
            })
        })
        .collect()
}
