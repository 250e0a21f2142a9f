//! SQLite storage: connection set-up, migrations, and every query the
//! service runs (runtime-checked `sqlx::query`, so no offline data is needed).

use std::collections::HashMap;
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
    /// The job whose documents this one serves (same spec, same build).
    pub reused_from: Option<String>,
    /// Who submitted it (`X-Fibernet-User`; empty when no one said).
    pub submitter: String,
    /// While queued: the jobs workers take before it ([`fill_queued_ahead`]).
    pub queued_ahead: Option<i64>,
}

const JOB_COLUMNS: &str =
    "seq, id, spec, spec_hash, status, progress, cancel_requested, attempts, \
     created_at, started_at, finished_at, error, code_version, reused_from, submitter";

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
        reused_from: r.try_get("reused_from")?,
        submitter: r.try_get("submitter")?,
        queued_ahead: None,
    })
}

/// Sets `queued_ahead` of the queued rows: the jobs workers take before
/// each, if every submitter's jobs are taken in turn ([`claim_next`] takes
/// the oldest job of a submitter with the fewest jobs running). A job that
/// is its submitter's `k`-th queued (from 0) has ahead of it those `k` and,
/// of each other submitter's `n` queued, `min(n, k)`, or `min(n, k + 1)` if
/// that submitter's oldest queued job is older than this one's submitter's.
/// Exact with one submitter (first in, first out) while no twin is deferred;
/// with several, as long as their running counts are even. Two reads of
/// the `(status, submitter)` index, none of them per row: each submitter's
/// count and oldest, and each row's rank among its submitter's. A page of
/// 50 beside 2000 queued takes 3.5-3.8 ms over HTTP (fastest of 7, two
/// runs), against 4.6-8.6 ms reading the whole queue into a map, and
/// 1.0-1.3 ms without `queued_ahead`.
pub async fn fill_queued_ahead(pool: &SqlitePool, rows: &mut [JobRow]) -> Result<(), sqlx::Error> {
    let queued: Vec<i64> = rows
        .iter()
        .filter(|r| r.status == "queued")
        .map(|r| r.seq)
        .collect();
    if queued.is_empty() {
        return Ok(());
    }
    let heads: Vec<(String, i64, i64)> = sqlx::query_as(
        "SELECT submitter, COUNT(*), MIN(seq) FROM jobs WHERE status = 'queued' GROUP BY submitter",
    )
    .fetch_all(pool)
    .await?;
    let ranks: Vec<(i64, i64)> = sqlx::query_as(
        "WITH ranked AS (SELECT seq, ROW_NUMBER() OVER (PARTITION BY submitter ORDER BY seq) - 1 AS k \
                         FROM jobs WHERE status = 'queued') \
         SELECT seq, k FROM ranked WHERE seq IN (SELECT value FROM json_each(?1))",
    )
    .bind(serde_json::to_string(&queued).expect("integers serialise"))
    .fetch_all(pool)
    .await?;
    let ranks: HashMap<i64, i64> = ranks.into_iter().collect();
    for r in rows.iter_mut().filter(|r| r.status == "queued") {
        // Claimed (or cancelled) since it was read: no place to give.
        let (Some(&k), Some(mine)) = (
            ranks.get(&r.seq),
            heads.iter().find(|(who, _, _)| *who == r.submitter),
        ) else {
            continue;
        };
        let ahead: i64 = heads
            .iter()
            .filter(|(who, _, _)| *who != r.submitter)
            .map(|(_, n, first)| (*n).min(k + i64::from(*first < mine.2)))
            .sum();
        r.queued_ahead = Some(k + ahead);
    }
    Ok(())
}

/// `reuse`: the job may be served from an earlier solve ([`reuse`]).
pub async fn insert_job(
    pool: &SqlitePool,
    id: &str,
    spec: &str,
    spec_hash: &str,
    reuse: bool,
    submitter: &str,
) -> Result<JobRow, sqlx::Error> {
    let sql = format!(
        "INSERT INTO jobs (id, spec, spec_hash, status, created_at, code_version, reuse, submitter) \
         VALUES (?, ?, ?, 'queued', ?, ?, ?, ?) RETURNING {JOB_COLUMNS}"
    );
    let row = sqlx::query(&sql)
        .bind(id)
        .bind(spec)
        .bind(spec_hash)
        .bind(now())
        .bind(crate::VERSION)
        .bind(reuse)
        .bind(submitter)
        .fetch_one(pool)
        .await?;
    let mut row = [job_from_row(&row)?];
    fill_queued_ahead(pool, &mut row).await?;
    let [row] = row;
    Ok(row)
}

pub async fn get_job(pool: &SqlitePool, id: &str) -> Result<Option<JobRow>, sqlx::Error> {
    let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?");
    let row = sqlx::query(&sql).bind(id).fetch_optional(pool).await?;
    let Some(row) = row.as_ref().map(job_from_row).transpose()? else {
        return Ok(None);
    };
    let mut row = [row];
    fill_queued_ahead(pool, &mut row).await?;
    let [row] = row;
    Ok(Some(row))
}

/// Filters of the job list.
#[derive(Debug, Default)]
pub struct ListFilter {
    pub status: Option<String>,
    pub created_after: Option<String>,
    pub created_before: Option<String>,
    /// Only jobs older (smaller seq) than this.
    pub before_seq: Option<i64>,
    /// Only jobs of this canonical spec.
    pub spec_hash: Option<String>,
    /// Only jobs of this submitter.
    pub submitter: Option<String>,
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
           AND (?6 IS NULL OR spec_hash = ?6) \
           AND (?7 IS NULL OR submitter = ?7) \
         ORDER BY seq DESC LIMIT ?5"
    );
    let rows = sqlx::query(&sql)
        .bind(&f.status)
        .bind(&f.created_after)
        .bind(&f.created_before)
        .bind(f.before_seq)
        .bind(f.limit)
        .bind(&f.spec_hash)
        .bind(&f.submitter)
        .fetch_all(pool)
        .await?;
    let mut rows = rows
        .iter()
        .map(job_from_row)
        .collect::<Result<Vec<_>, _>>()?;
    fill_queued_ahead(pool, &mut rows).await?;
    Ok(rows)
}

/// The seq of the job [`claim_next`] takes (`?2`: `defer_twins`). Each
/// submitter's oldest claimable job first (an index seek: the `(status,
/// submitter)` index holds each submitter's rows in seq order), then the
/// one of a submitter with the fewest running. With 2000 queued of three
/// submitters, ordering every queued job took 2.9 ms, this 0.17 ms (the
/// SELECT alone, fastest of 7; FIFO 0.01 ms).
const NEXT_JOB: &str = "SELECT h.seq FROM \
      (SELECT s.submitter AS who, \
         (SELECT q.seq FROM jobs q WHERE q.status = 'queued' AND q.submitter = s.submitter \
            AND NOT (?2 AND q.reuse = 1 AND EXISTS (SELECT 1 FROM jobs t \
              WHERE t.status = 'running' AND t.spec_hash = q.spec_hash AND t.spec = q.spec)) \
          ORDER BY q.seq LIMIT 1) AS seq \
       FROM (SELECT DISTINCT submitter FROM jobs WHERE status = 'queued') s) h \
    WHERE h.seq IS NOT NULL \
    ORDER BY (SELECT COUNT(*) FROM jobs r WHERE r.status = 'running' AND r.submitter = h.who), h.seq \
    LIMIT 1";

/// The spec of the job [`claim_next`] would take now, without taking it.
pub async fn next_spec(
    pool: &SqlitePool,
    defer_twins: bool,
) -> Result<Option<String>, sqlx::Error> {
    let sql = format!("SELECT spec FROM jobs WHERE seq = ({NEXT_JOB})");
    sqlx::query_scalar(&sql)
        // ?1 is the claim's `started_at`, unused here.
        .bind(0)
        .bind(defer_twins)
        .fetch_optional(pool)
        .await
}

/// Atomically takes the oldest queued job of a submitter with the fewest
/// jobs running (fair share; with one submitter, first in, first out).
/// SQLite runs one writer at a time, so the guarded UPDATE cannot hand one
/// job to two workers.
/// `defer_twins` (reuse on): a job whose twin (same canonical spec) is
/// running is passed over; the twin's success serves it
/// ([`finish_succeeded`]), and its failure leaves it to be claimed.
pub async fn claim_next(
    pool: &SqlitePool,
    defer_twins: bool,
) -> Result<Option<JobRow>, sqlx::Error> {
    let sql = format!(
        "UPDATE jobs SET status = 'running', started_at = ?1, attempts = attempts + 1, progress = NULL \
         WHERE seq = ({NEXT_JOB}) AND status = 'queued' \
         RETURNING {JOB_COLUMNS}"
    );
    let row = sqlx::query(&sql)
        .bind(now())
        .bind(defer_twins)
        .fetch_optional(pool)
        .await?;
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
/// a crash never leaves a succeeded job without its result. `made_by`: the
/// build that computed them ([`crate::build_key`]), if known. `serve_twins`
/// (reuse on): queued jobs of the same canonical spec that allow reuse are
/// served from this one in the same transaction (they were deferred while
/// it ran, [`claim_next`]). Returns how many were.
pub async fn finish_succeeded(
    pool: &SqlitePool,
    id: &str,
    result: &str,
    strains: &str,
    clusters: &str,
    progress: Option<&str>,
    interaction: Option<&Interaction>,
    made_by: Option<&str>,
    serve_twins: bool,
) -> Result<u64, sqlx::Error> {
    let mut tx = pool.begin().await?;
    sqlx::query(
        "INSERT OR REPLACE INTO results (job_id, result, strains, clusters, made_by) \
         VALUES (?, ?, ?, ?, ?)",
    )
    .bind(id)
    .bind(result)
    .bind(strains)
    .bind(clusters)
    .bind(made_by)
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
    let at = now();
    sqlx::query(
        "UPDATE jobs SET status = 'succeeded', finished_at = ?, progress = COALESCE(?, progress) \
         WHERE id = ? AND status = 'running'",
    )
    .bind(&at)
    .bind(progress)
    .bind(id)
    .execute(&mut *tx)
    .await?;
    let mut served = 0;
    if serve_twins {
        served = sqlx::query(
            "UPDATE jobs SET status = 'succeeded', reused_from = ?1, started_at = ?2, \
                 finished_at = ?2, progress = NULL \
             WHERE status = 'queued' AND reuse = 1 AND id != ?1 \
               AND spec_hash = (SELECT spec_hash FROM jobs WHERE id = ?1) \
               AND spec = (SELECT spec FROM jobs WHERE id = ?1)",
        )
        .bind(id)
        .bind(&at)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if served > 0 && interaction.is_some() {
            copy_interaction(&mut tx, id, &at).await?;
        }
    }
    tx.commit().await?;
    Ok(served)
}

/// Gives each job served from `source` that has no interaction row yet
/// (those just served) a copy of `source`'s, if it has one.
async fn copy_interaction(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    source: &str,
    at: &str,
) -> Result<(), sqlx::Error> {
    sqlx::query(
        "INSERT INTO interactions (job_id, size, p, kappa_tilde, seed, d_x, d_y, distance, \
         orientation, e_int, dn_tensile, dn_compressive, dd, created_at) \
         SELECT j.id, i.size, i.p, i.kappa_tilde, i.seed, i.d_x, i.d_y, i.distance, i.orientation, \
                i.e_int, i.dn_tensile, i.dn_compressive, i.dd, ?2 \
         FROM jobs j JOIN interactions i ON i.job_id = ?1 \
         WHERE j.reused_from = ?1 \
           AND NOT EXISTS (SELECT 1 FROM interactions k WHERE k.job_id = j.id)",
    )
    .bind(source)
    .bind(at)
    .execute(&mut **tx)
    .await?;
    Ok(())
}

/// Whether the query `source` (binding `?1` = the job or sweep to serve and
/// `?2` = the build) finds a source: a read, so that only a job or sweep
/// that will be served takes the write lock.
pub async fn has_source(
    pool: &SqlitePool,
    source: &str,
    id: &str,
    made_by: &str,
) -> Result<bool, sqlx::Error> {
    let any: Option<String> = sqlx::query_scalar(source)
        .bind(id)
        .bind(made_by)
        .fetch_optional(pool)
        .await?;
    Ok(any.is_some())
}

/// Serves job `id`, if it is still in state `from` (`queued`, or `running`
/// just claimed) and allows reuse, from the newest job solved (not itself
/// served so) from the same canonical spec by the same build `made_by`: the
/// job becomes `succeeded` with `reused_from` naming that job, whose
/// documents it then serves, and gets a copy of its interaction row. Same
/// spec, same build => same numbers, so nothing is solved twice. Returns
/// the updated row, or None (no such job solved, or the job moved on).
///
/// A read looks for the source first, so most submissions (new scenes) take
/// no write lock. The update then comes first in its transaction, so that
/// takes SQLite's write lock at once rather than upgrading a read (which
/// can fail under concurrent writers), and it chooses the source again.
pub async fn reuse(
    pool: &SqlitePool,
    id: &str,
    made_by: &str,
    from: &str,
) -> Result<Option<JobRow>, sqlx::Error> {
    const SOURCE: &str = "SELECT s.id AS source FROM jobs j \
           JOIN jobs s ON s.spec_hash = j.spec_hash AND s.spec = j.spec \
           JOIN results r ON r.job_id = s.id \
         WHERE j.id = ?1 AND s.id != j.id AND s.status = 'succeeded' \
           AND s.reused_from IS NULL AND r.made_by = ?2 \
         ORDER BY s.seq DESC LIMIT 1";
    if !has_source(pool, SOURCE, id, made_by).await? {
        return Ok(None);
    }
    let mut tx = pool.begin().await?;
    let at = now();
    let sql = format!(
        "UPDATE jobs SET status = 'succeeded', reused_from = src.source, \
             started_at = COALESCE(jobs.started_at, ?4), finished_at = ?4, progress = NULL \
         FROM ({SOURCE}) AS src \
         WHERE jobs.id = ?1 AND jobs.status = ?3 AND jobs.reuse = 1 \
         RETURNING {JOB_COLUMNS}"
    );
    let row = sqlx::query(&sql)
        .bind(id)
        .bind(made_by)
        .bind(from)
        .bind(&at)
        .fetch_optional(&mut *tx)
        .await?;
    let Some(row) = row.as_ref().map(job_from_row).transpose()? else {
        return Ok(None);
    };
    let source = row.reused_from.as_deref().expect("set by the update");
    copy_interaction(&mut tx, source, &at).await?;
    tx.commit().await?;
    Ok(Some(row))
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

/// What [`delete_job`] or [`delete_sweep`] found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Deleted {
    /// No such job or sweep.
    NotFound,
    /// Still queued or running (its status): nothing was deleted.
    Unfinished(String),
    /// Deleted. `heir`: the first job or sweep that was served from it,
    /// which now holds its documents (and serves the others).
    Done { heir: Option<String> },
}

/// The first statement of a deletion: a no-op write, so the transaction
/// holds SQLite's write lock from here on (reading first and writing later
/// can fail under concurrent writers); then the row's status and, if it
/// is finished, the first row served from it.
async fn begin_delete(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    table: &str,
    id: &str,
) -> Result<Result<Option<String>, Deleted>, sqlx::Error> {
    let status: Option<String> = sqlx::query_scalar(&format!(
        "UPDATE {table} SET status = status WHERE id = ? RETURNING status"
    ))
    .bind(id)
    .fetch_optional(&mut **tx)
    .await?;
    match status.as_deref() {
        None => return Ok(Err(Deleted::NotFound)),
        Some(s @ ("queued" | "running")) => return Ok(Err(Deleted::Unfinished(s.to_string()))),
        Some(_) => {}
    }
    let heir: Option<String> = sqlx::query_scalar(&format!(
        "SELECT id FROM {table} WHERE reused_from = ? ORDER BY seq LIMIT 1"
    ))
    .bind(id)
    .fetch_optional(&mut **tx)
    .await?;
    if let Some(h) = &heir {
        // The others are served from the heir now; the heir from itself.
        sqlx::query(&format!(
            "UPDATE {table} SET reused_from = CASE WHEN id = ?2 THEN NULL ELSE ?2 END \
             WHERE reused_from = ?1"
        ))
        .bind(id)
        .bind(h)
        .execute(&mut **tx)
        .await?;
    }
    Ok(Ok(heir))
}

/// Deletes a finished job with its documents and interaction row, in one
/// transaction. Jobs served from it lose nothing: the first of them is
/// handed its documents (`results` row) and serves the rest, as if it had
/// been solved itself (it stays a source for reuse: same spec, same build).
pub async fn delete_job(pool: &SqlitePool, id: &str) -> Result<Deleted, sqlx::Error> {
    let mut tx = pool.begin().await?;
    let heir = match begin_delete(&mut tx, "jobs", id).await? {
        Ok(heir) => heir,
        Err(found) => return Ok(found),
    };
    match &heir {
        Some(h) => sqlx::query("UPDATE results SET job_id = ? WHERE job_id = ?").bind(h),
        None => sqlx::query("DELETE FROM results WHERE job_id = ?"),
    }
    .bind(id)
    .execute(&mut *tx)
    .await?;
    for sql in [
        "DELETE FROM interactions WHERE job_id = ?",
        "DELETE FROM jobs WHERE id = ?",
    ] {
        sqlx::query(sql).bind(id).execute(&mut *tx).await?;
    }
    tx.commit().await?;
    Ok(Deleted::Done { heir })
}

/// Deletes a finished sweep, in one transaction. As for a job
/// ([`delete_job`]), the first sweep served from it is handed its result
/// (and the build that made it) and serves the rest.
pub async fn delete_sweep(pool: &SqlitePool, id: &str) -> Result<Deleted, sqlx::Error> {
    let mut tx = pool.begin().await?;
    let heir = match begin_delete(&mut tx, "sweeps", id).await? {
        Ok(heir) => heir,
        Err(found) => return Ok(found),
    };
    if let Some(h) = &heir {
        sqlx::query(
            "UPDATE sweeps SET (result, made_by) = \
                 (SELECT s.result, s.made_by FROM sweeps s WHERE s.id = ?1) \
             WHERE id = ?2",
        )
        .bind(id)
        .bind(h)
        .execute(&mut *tx)
        .await?;
    }
    sqlx::query("DELETE FROM sweeps WHERE id = ?")
        .bind(id)
        .execute(&mut *tx)
        .await?;
    tx.commit().await?;
    Ok(Deleted::Done { heir })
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
    // A reused job's documents are those of the job it names.
    let sql = format!(
        "SELECT r.{col} FROM jobs j JOIN results r ON r.job_id = COALESCE(j.reused_from, j.id) \
         WHERE j.id = ?"
    );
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

#[cfg(test)]
mod tests {
    use super::*;

    async fn pool() -> (tempfile::TempDir, SqlitePool) {
        let dir = tempfile::tempdir().unwrap();
        let url = format!("sqlite://{}", dir.path().join("t.db").display());
        let pool = connect(&url).await.unwrap();
        (dir, pool)
    }

    /// A job of spec `spec`, claimed and ended as `status` (with documents
    /// made by `made_by` when it succeeded).
    async fn job(pool: &SqlitePool, spec: &str, status: &str, made_by: Option<&str>) -> String {
        let id = uuid::Uuid::now_v7().hyphenated().to_string();
        insert_job(pool, &id, spec, &format!("hash of {spec}"), true, "")
            .await
            .unwrap();
        // As a worker's claim would, whatever else is queued.
        sqlx::query("UPDATE jobs SET status = 'running', attempts = 1 WHERE id = ?")
            .bind(&id)
            .execute(pool)
            .await
            .unwrap();
        match status {
            "succeeded" => {
                finish_succeeded(pool, &id, "r", "s", "c", None, None, made_by, false)
                    .await
                    .unwrap();
            }
            s => finish_other(pool, &id, s, None).await.unwrap(),
        }
        id
    }

    async fn queued(pool: &SqlitePool, spec: &str, reuse: bool) -> String {
        let id = uuid::Uuid::now_v7().hyphenated().to_string();
        insert_job(pool, &id, spec, &format!("hash of {spec}"), reuse, "")
            .await
            .unwrap();
        id
    }

    /// Workers share themselves out among submitters: the oldest job of
    /// one with the fewest running goes first, each one's own in order; and
    /// `queued_ahead` foretells that order while jobs are taken in turn.
    #[tokio::test]
    async fn workers_take_each_submitters_jobs_in_turn() {
        let (_dir, pool) = pool().await;
        let mut ids = vec![];
        for (who, spec) in [
            ("alice", "a1"),
            ("alice", "a2"),
            ("alice", "a3"),
            ("bob", "b1"),
            ("", "n1"),
            ("bob", "b2"),
        ] {
            let id = uuid::Uuid::now_v7().hyphenated().to_string();
            insert_job(&pool, &id, spec, &format!("hash of {spec}"), true, who)
                .await
                .unwrap();
            ids.push(id);
        }
        let mut foretold = vec![];
        for id in &ids {
            let r = get_job(&pool, id).await.unwrap().unwrap();
            foretold.push((r.spec, r.queued_ahead.unwrap()));
        }
        let mut order = vec![];
        while let Some(r) = claim_next(&pool, false).await.unwrap() {
            assert_eq!(r.queued_ahead, None);
            order.push(r.spec);
        }
        assert_eq!(order, ["a1", "b1", "n1", "a2", "b2", "a3"]);
        for (spec, ahead) in foretold {
            let at = order.iter().position(|s| *s == spec).unwrap();
            assert_eq!(ahead, at as i64, "{spec}");
        }
    }

    #[tokio::test]
    async fn only_a_solve_of_the_same_spec_by_the_same_build_is_reused() {
        let (_dir, pool) = pool().await;
        job(&pool, "A", "failed", None).await;
        job(&pool, "A", "cancelled", None).await;
        job(&pool, "B", "succeeded", Some("build 1")).await;
        job(&pool, "A", "succeeded", None).await;
        job(&pool, "A", "succeeded", Some("build 2")).await;
        let target = queued(&pool, "A", true).await;
        // Failed, cancelled, another spec, an unknown build, another build.
        assert!(reuse(&pool, &target, "build 1", "queued")
            .await
            .unwrap()
            .is_none());
        assert_eq!(
            get_job(&pool, &target).await.unwrap().unwrap().status,
            "queued"
        );

        let source = job(&pool, "A", "succeeded", Some("build 1")).await;
        // Not from a state the job is not in.
        assert!(reuse(&pool, &target, "build 1", "running")
            .await
            .unwrap()
            .is_none());
        let row = reuse(&pool, &target, "build 1", "queued")
            .await
            .unwrap()
            .expect("served");
        assert_eq!(row.status, "succeeded");
        assert_eq!(row.reused_from.as_deref(), Some(source.as_str()));
        assert_eq!(row.attempts, 0);
        assert!(row.started_at.is_some() && row.finished_at.is_some());
        assert_eq!(
            get_document(&pool, &target, Document::Strains)
                .await
                .unwrap(),
            Some("s".to_string())
        );
        // Once served, never again (it is no longer queued).
        assert!(reuse(&pool, &target, "build 1", "queued")
            .await
            .unwrap()
            .is_none());

        // The newest solve is the source; a served job never is.
        let newer = job(&pool, "A", "succeeded", Some("build 1")).await;
        let next = queued(&pool, "A", true).await;
        let row = reuse(&pool, &next, "build 1", "queued")
            .await
            .unwrap()
            .unwrap();
        assert_eq!(row.reused_from.as_deref(), Some(newer.as_str()));

        // A job that asked for a solve of its own is not served, queued or claimed.
        let own = queued(&pool, "A", false).await;
        assert!(reuse(&pool, &own, "build 1", "queued")
            .await
            .unwrap()
            .is_none());
        assert_eq!(claim_next(&pool, true).await.unwrap().unwrap().id, own);
        assert!(reuse(&pool, &own, "build 1", "running")
            .await
            .unwrap()
            .is_none());

        // A claimed job is served as it runs (claimed beside its running
        // twin `own` only without deferral).
        let claimed = queued(&pool, "A", true).await;
        assert!(claim_next(&pool, true).await.unwrap().is_none());
        assert_eq!(claim_next(&pool, false).await.unwrap().unwrap().id, claimed);
        let row = reuse(&pool, &claimed, "build 1", "running")
            .await
            .unwrap()
            .unwrap();
        assert_eq!((row.status.as_str(), row.attempts), ("succeeded", 1));
    }

    #[tokio::test]
    async fn a_twin_of_a_running_job_waits_for_it_and_is_served_by_it() {
        let (_dir, pool) = pool().await;
        let running = queued(&pool, "C", true).await;
        assert_eq!(claim_next(&pool, true).await.unwrap().unwrap().id, running);
        let twin = queued(&pool, "C", true).await;
        let own = queued(&pool, "C", false).await;
        let other = queued(&pool, "D", true).await;
        // The twin is passed over, not the one that asked for its own solve.
        assert_eq!(claim_next(&pool, true).await.unwrap().unwrap().id, own);
        assert_eq!(claim_next(&pool, true).await.unwrap().unwrap().id, other);
        assert!(claim_next(&pool, true).await.unwrap().is_none());
        let interaction = Interaction {
            job_id: running.clone(),
            e_int: Some(-1.5),
            ..Default::default()
        };
        let served = finish_succeeded(
            &pool,
            &running,
            "r",
            "s",
            "c",
            None,
            Some(&interaction),
            Some("b"),
            true,
        )
        .await
        .unwrap();
        assert_eq!(served, 1);
        let t = get_job(&pool, &twin).await.unwrap().unwrap();
        assert_eq!((t.status.as_str(), t.attempts), ("succeeded", 0));
        assert_eq!(t.reused_from.as_deref(), Some(running.as_str()));
        assert_eq!(
            get_document(&pool, &twin, Document::Result).await.unwrap(),
            Some("r".to_string())
        );
        let rows = list_interactions(&pool, None, None, None, 10)
            .await
            .unwrap();
        let mut ids: Vec<&str> = rows.iter().map(|r| r.job_id.as_str()).collect();
        ids.sort();
        let mut want = vec![running.as_str(), twin.as_str()];
        want.sort();
        assert_eq!(ids, want);
        assert!(rows.iter().all(|r| r.e_int == Some(-1.5)));
        assert_eq!(
            get_job(&pool, &own).await.unwrap().unwrap().status,
            "running"
        );

        // Without reuse nothing waits.
        let again = queued(&pool, "D", true).await;
        assert_eq!(claim_next(&pool, false).await.unwrap().unwrap().id, again);
    }
}
