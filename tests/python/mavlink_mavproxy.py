#!/usr/bin/env python3
"""MAVProxy, headless, against the wipcar MAVLink service.

MAVProxy 1.8.75 with `--daemon --non-interactive` never exits by itself and runs `--cmd` before
the link is up, so this script watches its output: it must detect the vehicle, go online,
download the whole parameter list and save it (mav.parm), with no error line; then MAVProxy is
stopped (SIGTERM to its own process group). Its telemetry log must read back with mavlogdump.

Usage: mavlink_mavproxy.py HARNESS_BINARY WORKDIR
"""
import json
import os
import re
import signal
import subprocess
import sys
import time

HARNESS, WORK = sys.argv[1], sys.argv[2]
os.makedirs(WORK, exist_ok=True)
BIN = os.path.dirname(sys.executable)
FAILURES = []
N = 0


def check(cond, what):
    global N
    N += 1
    print(("  ok   " if cond else "  FAIL ") + what)
    if not cond:
        FAILURES.append(what)


harness = subprocess.Popen([HARNESS, "--mavlink", "tcpin:127.0.0.1:0"], stdout=subprocess.PIPE,
                           stderr=open(os.path.join(WORK, "harness.stderr"), "w"), text=True)
ready = json.loads(harness.stdout.readline())
port = ready["links"][0]["local"]

out_path = os.path.join(WORK, "mavproxy.out")
cmd = [sys.executable, os.path.join(BIN, "mavproxy.py"), f"--master=tcp:{port}", "--daemon",
       "--non-interactive", "--default-modules=param,link,log,cmdlong,signing,mode",
       f"--state-basedir={WORK}", f"--logfile={os.path.join(WORK, 'mavproxy.tlog')}",
       "--cmd=set heartbeat 1"]
mp = subprocess.Popen(cmd, stdout=open(out_path, "w"), stderr=subprocess.STDOUT, start_new_session=True)
deadline = time.time() + 60
text = ""
while time.time() < deadline:
    time.sleep(0.5)
    text = open(out_path).read()
    if re.search(r"Saved \d+ parameters", text) or mp.poll() is not None:
        break
time.sleep(1.0)  # let it run a little longer online, to catch late errors
os.killpg(mp.pid, signal.SIGTERM)
try:
    mp.wait(timeout=20)
except subprocess.TimeoutExpired:
    os.killpg(mp.pid, signal.SIGKILL)
    mp.wait()
text = open(out_path).read()
print("---- MAVProxy output ----\n" + text + "-------------------------")
harness.terminate()
done = json.loads(harness.communicate(timeout=20)[0].strip().splitlines()[-1])

check("Detected vehicle 1:1" in text, "MAVProxy detects vehicle 1:1")
check("online system 1" in text, "MAVProxy reports the system online")
m = re.search(r"Received (\d+) parameters", text)
check(m is not None, "MAVProxy received the parameters")
count = int(m.group(1)) if m else -1
saved = re.search(r"Saved (\d+) parameters to (\S+)", text)
check(saved is not None and int(saved.group(1)) == count, "MAVProxy saved every parameter")
errors = [l for l in text.splitlines()
          if re.search(r"(?i)error|exception|traceback|fail|timeout|unknown|bad|lost", l)]
check(not errors, f"no error lines in MAVProxy's output {errors}")
parm = os.path.join(WORK, "mav.parm")
values = {}
if os.path.exists(parm):
    for line in open(parm):
        parts = line.split()
        if len(parts) >= 2:
            values[parts[0]] = float(parts[1])
check(len(values) == count and count >= 10, f"mav.parm holds {len(values)} of {count} parameters")
check(abs(values.get("LIM_SPEED", -1) - 3.0) < 1e-6 and values.get("GCS_LOSS_ACT") == 1.0,
      "mav.parm values match the vehicle's")
check(done["mavlink"]["rx_frames"] > 0 and done["mavlink"]["rx_undecodable"] == 0,
      f"harness decoded everything MAVProxy sent ({done['mavlink']})")
dump = subprocess.run([sys.executable, os.path.join(BIN, "mavlogdump.py"),
                       os.path.join(WORK, "mavproxy.tlog")], capture_output=True, text=True, timeout=120)
check(dump.returncode == 0 and " HEARTBEAT {" in dump.stdout and " PARAM_VALUE {" in dump.stdout,
      "MAVProxy's own tlog of our link reads back with mavlogdump")
print(f"{N - len(FAILURES)}/{N} checks passed")
sys.exit(1 if FAILURES else 0)
