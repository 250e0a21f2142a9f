-- Jobs: one row per accepted scene. `seq` gives FIFO claiming and a stable
-- newest-first order for listing and cursors; `id` is the public uuid.
CREATE TABLE jobs (
    seq              INTEGER PRIMARY KEY AUTOINCREMENT,
    id               TEXT    NOT NULL UNIQUE,
    spec             TEXT    NOT NULL,          -- canonical spec JSON
    spec_hash        TEXT    NOT NULL,
    status           TEXT    NOT NULL CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    progress         TEXT,                      -- JSON, last persisted Progress
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    attempts         INTEGER NOT NULL DEFAULT 0,
    created_at       TEXT    NOT NULL,          -- RFC 3339 UTC, fixed width: sorts as text
    started_at       TEXT,
    finished_at      TEXT,
    error            TEXT,
    code_version     TEXT    NOT NULL
);
CREATE INDEX jobs_status_seq ON jobs (status, seq);
CREATE INDEX jobs_created_at ON jobs (created_at);
CREATE INDEX jobs_spec_hash ON jobs (spec_hash);

CREATE TABLE results (
    job_id   TEXT NOT NULL PRIMARY KEY REFERENCES jobs (id),
    result   TEXT NOT NULL,   -- exactly scene::to_json, served byte for byte
    strains  TEXT NOT NULL,
    clusters TEXT NOT NULL
);

-- Two-dipole interaction energies as rows, so they can be queried across jobs.
CREATE TABLE interactions (
    job_id         TEXT    NOT NULL PRIMARY KEY REFERENCES jobs (id),
    size           INTEGER NOT NULL,
    p              REAL    NOT NULL,
    kappa_tilde    REAL    NOT NULL,
    seed           INTEGER NOT NULL,
    d_x            REAL,
    d_y            REAL,
    distance       REAL,
    orientation    REAL,     -- dipole 1 axis, degrees from the x axis
    e_int          REAL,
    dn_tensile     REAL,
    dn_compressive REAL,
    dd             REAL,
    created_at     TEXT    NOT NULL
);
CREATE INDEX interactions_p_kappa ON interactions (p, kappa_tilde);
