#!/usr/bin/python3
"""A raw-line session with cellvisord from Python's standard library, as an integrator would
script it: login, a batch, a notification, a subscription and a run to Complete."""
import hashlib, json, os, re, signal, socket, subprocess, sys, tempfile, time

daemon, cell = sys.argv[1], sys.argv[2]
tmp = tempfile.mkdtemp(prefix="cellvisor-api-py-")
token = "python-operator"
with open(os.path.join(tmp, "tokens"), "w") as f:
    f.write("operator %s python\n" % hashlib.sha256(token.encode()).hexdigest())
# The daemon writes through its own descriptor; reading goes through another open of the file,
# since seeking a descriptor it shares would move the daemon's write position too.
err_path = os.path.join(tmp, "stderr")
err = open(err_path, "w")
proc = subprocess.Popen([daemon, cell, "--virtual-time", "--listen", "127.0.0.1:0",
                         "--tokens", os.path.join(tmp, "tokens")], stdout=subprocess.DEVNULL, stderr=err)
try:
    port = None
    for _ in range(2000):
        with open(err_path) as r:
            m = re.search(r"api listening on 127\.0\.0\.1:(\d+)", r.read())
        if m:
            port = int(m.group(1))
            break
        if proc.poll() is not None:
            sys.exit("cellvisord exited early")
        time.sleep(0.005)
    assert port, "no port announced"
    s = socket.create_connection(("127.0.0.1", port), timeout=10)
    f = s.makefile("rwb")

    def send(obj):
        f.write((json.dumps(obj) + "\n").encode())
        f.flush()

    def recv():
        line = f.readline()
        assert line.endswith(b"\n"), "connection closed"
        return json.loads(line)

    send({"jsonrpc": "2.0", "id": "login", "method": "session.login", "params": {"token": token}})
    r = recv()
    assert r == {"jsonrpc": "2.0", "id": "login", "result": {"role": "operator", "label": "python"}}, r
    send([{"jsonrpc": "2.0", "id": 1, "method": "cell.state"},
          {"jsonrpc": "2.0", "method": "cell.state"},
          {"jsonrpc": "2.0", "id": 2, "method": "device.list"}])
    r = recv()
    assert [x["id"] for x in r] == [1, 2], r
    assert r[0]["result"]["state"] == "Idle" and len(r[1]["result"]) == 2, r
    send({"jsonrpc": "2.0", "id": 3, "method": "events.subscribe", "params": {"kinds": ["state"]}})
    assert recv()["result"]["subscribed"] is True
    send({"jsonrpc": "2.0", "id": 4, "method": "cell.command", "params": {"command": "start"}})
    states, reply = [], None
    while "Complete" not in states:
        m = recv()
        if m.get("method") == "event":
            states.append(m["params"]["state"])
        elif m.get("id") == 4:
            reply = m
    assert reply and "Start" not in reply["result"]["commands"], reply
    assert states[:2] == ["Starting", "Execute"], states
    assert states[-2:] == ["Completing", "Complete"], states
    print("python session ok:", " -> ".join(states))
finally:
    proc.send_signal(signal.SIGTERM)
    proc.wait(10)
    assert proc.returncode == 0, "cellvisord exited %d" % proc.returncode
