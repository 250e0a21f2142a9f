#!/usr/bin/env python3
"""A fibernet client from Python's standard library alone.

From the shell (the service at $FIBERNET_URL, default http://127.0.0.1:8080;
jobs are submitted as $FIBERNET_USER, default your login name, so the
service shares its workers out fairly between you and your colleagues):

    python3 examples/client.py examples/single.json > result.json
    python3 examples/client.py --sweep examples/fig3_sweep.json --csv > rows.csv

The result is printed byte for byte as the service stores it (the document
`fibernet solve` prints); progress goes to stderr. Exit status: 0 when the
job or sweep succeeded, 1 when it failed or was cancelled, 2 when the
service refused the spec (the message names the field).

From Python:

    import sys; sys.path.insert(0, "examples")
    from client import Fibernet
    fn = Fibernet()
    job = fn.submit({"network": {"size": 16}, "dipoles": [{"nodes": [136, 140]}]})
    job = fn.wait(job["id"])
    result = fn.result(job["id"])         # a dict; fn.get_text(...) for bytes
    print(result["energy"]["elastic"], result["solver"]["max_force"])
"""

import argparse
import getpass
import json
import os
import sys
import time
import urllib.error
import urllib.request

FINISHED = ("succeeded", "failed", "cancelled")


class FibernetError(Exception):
    """An error answer: `status` (HTTP), `code`, `message`, `field`."""

    def __init__(self, status, code, message, field=None):
        super().__init__(f"{status} {code}: {message}" + (f" (field `{field}`)" if field else ""))
        self.status, self.code, self.message, self.field = status, code, message, field


class Fibernet:
    def __init__(self, url=None, user=None, timeout=60.0):
        """`user`: who submits (`X-Fibernet-User`); default $FIBERNET_USER or
        the login name; "" submits anonymously."""
        self.url = (url or os.environ.get("FIBERNET_URL") or "http://127.0.0.1:8080").rstrip("/")
        if user is None:
            user = os.environ.get("FIBERNET_USER")
        if user is None:
            try:
                user = getpass.getuser()
            except Exception:
                user = ""
        self.user = user
        self.timeout = timeout

    def request(self, method, path, body=None):
        """The answer's body as bytes; raises FibernetError on an error answer."""
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path, data=data, method=method)
        if data is not None:
            req.add_header("Content-Type", "application/json")
        if self.user and method == "POST":
            req.add_header("X-Fibernet-User", self.user)
        with self._open(req, self.timeout) as r:
            return r.read()

    @staticmethod
    def _open(req, timeout):
        """The open answer; raises FibernetError on an error answer."""
        try:
            return urllib.request.urlopen(req, timeout=timeout)
        except urllib.error.HTTPError as e:
            text = e.read().decode(errors="replace")
            try:
                err = json.loads(text)["error"]
            except (ValueError, KeyError, TypeError):
                raise FibernetError(e.code, "http_error", text) from None
            raise FibernetError(e.code, err.get("code"), err.get("message"), err.get("field")) from None

    def get(self, path):
        return json.loads(self.request("GET", path))

    def get_text(self, path):
        return self.request("GET", path).decode()

    # ---- jobs ----
    def submit(self, spec, reuse=True):
        """Submits a scene spec (a dict); returns the queued job."""
        return json.loads(self.request("POST", "/v1/jobs" + ("" if reuse else "?reuse=false"), spec))

    def job(self, job_id):
        return self.get(f"/v1/jobs/{job_id}")

    @staticmethod
    def _until_finished(fetch, poll, report):
        while True:
            x = fetch()
            if report:
                report(x)
            if x["status"] in FINISHED:
                return x
            time.sleep(poll)

    def _events(self, kind, id):
        """Yields the job or sweep (`kind`) each time it changes
        (`/v1/{kind}s/{id}/events`, server-sent events) until it has
        finished. A stream cut before that (the service restarting) ends
        the iteration early."""
        req = urllib.request.Request(f"{self.url}/v1/{kind}s/{id}/events",
                                     headers={"Accept": "text/event-stream"})
        # The service sends a keep-alive comment every 15 s.
        with self._open(req, max(self.timeout, 60.0)) as r:
            event, data = "message", []
            for raw in r:
                line = raw.decode().rstrip("\r\n")
                if line.startswith(":"):
                    continue
                if line.startswith("event:"):
                    event = line[6:].strip()
                elif line.startswith("data:"):
                    data.append(line[5:].removeprefix(" "))
                elif not line and data:
                    if event == kind:
                        yield json.loads("\n".join(data))
                    elif event == "deleted":
                        raise FibernetError(404, "not_found", f"{kind} {id} was deleted")
                    event, data = "message", []

    def _follow(self, kind, id, fetch, poll, report):
        """Follows the events until finished; where the stream is cut (a
        restart), polls every `poll` seconds instead."""
        try:
            for x in self._events(kind, id):
                if report:
                    report(x)
                if x["status"] in FINISHED:
                    return x
        except (OSError, ValueError):
            pass
        return self._until_finished(fetch, poll, report)

    def events(self, job_id):
        """Yields the job each time it changes until it has finished, or
        until the stream is cut."""
        return self._events("job", job_id)

    def wait(self, job_id, poll=0.5, report=None):
        """Follows the job's events until it has finished; returns it.
        `report(job)` is called on each change (for progress). Where the
        stream is cut (a restart), polls every `poll` seconds instead."""
        return self._follow("job", job_id, lambda: self.job(job_id), poll, report)

    def result(self, job_id):
        return self.get(f"/v1/jobs/{job_id}/result")

    def strains(self, job_id):
        return self.get(f"/v1/jobs/{job_id}/strains")

    def clusters(self, job_id):
        return self.get(f"/v1/jobs/{job_id}/clusters")

    def cancel(self, job_id):
        return json.loads(self.request("POST", f"/v1/jobs/{job_id}/cancel"))

    # ---- sweeps ----
    def submit_sweep(self, spec, reuse=True):
        return json.loads(self.request("POST", "/v1/sweeps" + ("" if reuse else "?reuse=false"), spec))

    def sweep(self, sweep_id):
        return self.get(f"/v1/sweeps/{sweep_id}")

    def wait_sweep(self, sweep_id, poll=1.0, report=None):
        """As `wait`, for a sweep (`/v1/sweeps/{id}/events`)."""
        return self._follow("sweep", sweep_id, lambda: self.sweep(sweep_id), poll, report)

    def sweep_results(self, sweep_id, csv=False, table=None):
        """The rows as a dict, or with `csv` as CSV text (`table="ensembles"`
        for the ensemble table)."""
        q = "?format=csv" + (f"&table={table}" if table else "") if csv else ""
        path = f"/v1/sweeps/{sweep_id}/results{q}"
        return self.get_text(path) if csv else self.get(path)


def _progress(x):
    """One line on stderr per change of state or progress."""
    if x["status"] == "queued":
        line = f"queued, {x.get('queued_ahead')} ahead"
    elif x["status"] == "running" and "points" in x:
        line = f"running, {x['points_done']}/{x['points']} points"
    elif x["status"] == "running" and x.get("progress"):
        p = x["progress"]
        line = f"running, step {p['step']}/{p['steps']}, iteration {p['iteration']}, |F| {p['max_force']:.1e}"
    else:
        line = x["status"]
    if line != getattr(_progress, "last", None):
        print(f"{x['id']}: {line}", file=sys.stderr)
        _progress.last = line


def main(argv=None):
    ap = argparse.ArgumentParser(description="Submit a scene (or a sweep) to fibernet, wait, print its result.")
    ap.add_argument("spec", help="the spec file (JSON), or - for stdin")
    ap.add_argument("--server", help="the service's URL (default $FIBERNET_URL or http://127.0.0.1:8080)")
    ap.add_argument("--sweep", action="store_true", help="the spec is a sweep")
    ap.add_argument("--csv", action="store_true", help="sweep: print the rows as CSV")
    ap.add_argument("--no-reuse", action="store_true", help="solve even if this build solved the spec before")
    a = ap.parse_args(argv)
    spec = json.load(sys.stdin if a.spec == "-" else open(a.spec))
    fn = Fibernet(a.server)
    try:
        if a.sweep:
            s = fn.wait_sweep(fn.submit_sweep(spec, reuse=not a.no_reuse)["id"], report=_progress)
            if s["status"] != "succeeded":
                print(f"sweep {s['id']} {s['status']}: {s.get('error') or ''}", file=sys.stderr)
                return 1
            text = fn.sweep_results(s["id"], csv=a.csv) if a.csv else fn.get_text(f"/v1/sweeps/{s['id']}/results")
        else:
            job = fn.wait(fn.submit(spec, reuse=not a.no_reuse)["id"], report=_progress)
            if job["status"] != "succeeded":
                print(f"job {job['id']} {job['status']}: {job.get('error') or ''}", file=sys.stderr)
                return 1
            text = fn.get_text(f"/v1/jobs/{job['id']}/result")
    except FibernetError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2 if e.status in (400, 415, 422) else 1
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
