"""What idle watchers cost the service: N long-polls (`/wait`) held on
queued jobs for 20 s while one worker runs a long FIRE solve (L = 256),
and the service's CPU time beside the solver's thread.

    fibernet serve --addr 127.0.0.1:18210 --database sqlite:///tmp/w.db --workers 1 &
    python3 bench/service/idle_waits.py http://127.0.0.1:18210 $! 50
"""
import json, os, sys, threading, time, urllib.request, datetime
base = sys.argv[1]; pid = int(sys.argv[2]); n = int(sys.argv[3])
def post(path, body):
    r = urllib.request.Request(base + path, data=json.dumps(body).encode(), headers={"content-type": "application/json"}, method="POST")
    return json.loads(urllib.request.urlopen(r).read())
def threads():
    out = {}
    for t in os.listdir(f"/proc/{pid}/task"):
        f = open(f"/proc/{pid}/task/{t}/stat").read().split(")")[1].split()
        out[t] = (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
    return out
def cpu_without_solver(a, b):
    # The blocker's solve is one thread at ~100 %: leave out the busiest.
    d = sorted((b[t] - a.get(t, 0.0) for t in b), reverse=True)
    print("threads' CPU s:", [round(x, 2) for x in d if x > 0.005], file=sys.stderr)
    return sum(d[1:]), d[0]
post("/v1/jobs?reuse=false", {"network": {"size": 256}, "dipoles": [{"nodes": [32896, 32900]}], "solver": {"method": "fire", "force_tol": 1e-10}})
time.sleep(1)
ids = [post("/v1/jobs?reuse=false", {"network": {"size": 16}, "dipoles": [{"nodes": [136, 140]}]})["id"] for _ in range(n)]
stop = time.time() + 20
calls = [0]
def poller(i):
    while time.time() < stop:
        j = json.loads(urllib.request.urlopen(f"{base}/v1/jobs/{i}/wait?timeout={max(1, stop - time.time()):.1f}").read())
        calls[0] += 1
        assert j["status"] == "queued", j["status"]
ts = [threading.Thread(target=poller, args=(i,)) for i in ids]
c0 = threads(); t0 = time.time()
for t in ts: t.start()
for t in ts: t.join()
rest, solver = cpu_without_solver(c0, threads())
print(f"{calls[0]} answers;", end=" ")
print(f"{n} long-polls for {time.time()-t0:.1f} s: server CPU {rest:.2f} s beside the solver thread's {solver:.1f} s")
