-- Result reuse. A job whose canonical spec was already solved by the same
-- build (`made_by`: `fibernet::build_key`) is served that job's documents
-- instead of being solved again; `reused_from` names that job, whose
-- `results` row stays the only copy. `reuse = 0`: the client asked for a
-- solve of its own (`POST /v1/jobs?reuse=false`). Results stored before
-- this migration have no `made_by` and are never served again.
ALTER TABLE results ADD COLUMN made_by TEXT;
ALTER TABLE jobs ADD COLUMN reused_from TEXT REFERENCES jobs (id);
ALTER TABLE jobs ADD COLUMN reuse INTEGER NOT NULL DEFAULT 1;
-- The same for sweeps: a reused sweep serves its source's `result`.
ALTER TABLE sweeps ADD COLUMN made_by TEXT;
ALTER TABLE sweeps ADD COLUMN reused_from TEXT REFERENCES sweeps (id);
ALTER TABLE sweeps ADD COLUMN reuse INTEGER NOT NULL DEFAULT 1;
