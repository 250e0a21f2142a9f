"""How soon a long-poll (`/wait`) hears of a job's end: the time from the
job's `finished_at` to the answer, over 20 small jobs, one at a time.

    fibernet serve --addr 127.0.0.1:18210 --database sqlite:///tmp/w.db --workers 1 &
    python3 bench/service/wait_lag.py http://127.0.0.1:18210
"""
import json, sys, time, urllib.request, datetime, statistics
base = sys.argv[1]
def post(path, body):
    r = urllib.request.Request(base + path, data=json.dumps(body).encode(), headers={"content-type": "application/json"}, method="POST")
    return json.loads(urllib.request.urlopen(r).read())
lags = []
for k in range(20):
    j = post("/v1/jobs?reuse=false", {"network": {"size": 24}, "dipoles": [{"nodes": [300, 304]}], "solver": {"method": "fire", "force_tol": 1e-8}})
    while True:
        j = json.loads(urllib.request.urlopen(f"{base}/v1/jobs/{j['id']}/wait?timeout=20").read())
        got = time.time()
        if j["status"] not in ("queued", "running"):
            break
    end = datetime.datetime.fromisoformat(j["finished_at"].replace("Z", "+00:00")).timestamp()
    lags.append((got - end) * 1e3)
lags.sort()
print(f"lag ms: median {statistics.median(lags):.1f}, min {lags[0]:.1f}, max {lags[-1]:.1f}")
