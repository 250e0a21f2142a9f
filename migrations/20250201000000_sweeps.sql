-- Sweeps: one row per accepted sweep spec. A sweep is run whole by one
-- worker through the study runner (so its sub-solve cache spans all its
-- points); progress is points done / points.
CREATE TABLE sweeps (
    seq              INTEGER PRIMARY KEY AUTOINCREMENT,
    id               TEXT    NOT NULL UNIQUE,
    spec             TEXT    NOT NULL,          -- the sweep spec as submitted
    spec_hash        TEXT    NOT NULL,
    status           TEXT    NOT NULL CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    points           INTEGER NOT NULL,          -- scene points plus map networks
    points_done      INTEGER NOT NULL DEFAULT 0,
    progress         TEXT,                      -- JSON StudyProgress
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    attempts         INTEGER NOT NULL DEFAULT 0,
    created_at       TEXT    NOT NULL,
    started_at       TEXT,
    finished_at      TEXT,
    error            TEXT,
    code_version     TEXT    NOT NULL,
    result           TEXT                       -- sweep result JSON (partial when cancelled)
);
CREATE INDEX sweeps_status_seq ON sweeps (status, seq);
