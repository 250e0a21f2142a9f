-- Fair share: each job records who submitted it (`X-Fibernet-User`; '' when
-- no one said), and a worker takes the oldest queued job of a submitter
-- with the fewest jobs running, so one user's batch does not hold back
-- another's job. With one submitter this is first in, first out, as before.
ALTER TABLE jobs ADD COLUMN submitter TEXT NOT NULL DEFAULT '';
CREATE INDEX jobs_status_submitter ON jobs (status, submitter);
