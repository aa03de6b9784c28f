#!/usr/bin/env bash
# A multi-process Armada run on this machine: one replay, one learner and N actors as
# separate `armada` processes on loopback (the replay listens, the others connect).
#
#   deploy/local.sh [start] [--task push-grasp|pick-place] [--actors N] [--run-dir DIR] [--run-id ID]
#                   [--port P] [--metrics-port P] [--prometheus-port P]
#                   [--max-restarts N] [-- extra armada flags, e.g. --set k=v]
#   deploy/local.sh stop   [--run-dir DIR] [--run-id ID]   # stops what `start` started
#   deploy/local.sh status [--run-dir DIR] [--run-id ID]   # processes, restarts, bus liveliness
#
# `start` stays in the foreground and prints progress; Ctrl-C stops every process it
# started (actors, then the learner, which writes a checkpoint, then the replay, which
# syncs its log). Each role runs under a supervisor: a role that exits abnormally (a
# crash, a signal such as SIGKILL) is restarted after 1 s, then 2, 4, … up to 30 s;
# after --max-restarts restarts (default 5; 0: never restart) its supervisor gives up
# and says so on stderr and in the role's log. A clean exit (code 0) is not restarted.
# Logs: <run>/logs/<name>.log (appended across restarts); supervisor pids: <run>/pids;
# each role's live process and restart count: <run>/roles/<name>.pid, .restarts. When a
# `prometheus` binary is on PATH it is started too, scraping every /metrics
# (deploy/prometheus.yml).
# ARMADA=path/to/armada overrides the binary (default: target/release/armada, built
# with `cargo build --release` when missing).
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/.." && pwd)
cmd=start
case "${1:-}" in start|stop|status) cmd=$1; shift ;; esac

task=push-grasp actors=2 run_dir=runs run_id=local port=7447 metrics_port=9464 prom_port=9090 max_restarts=5 extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --task) task=$2; shift 2 ;;
    --actors) actors=$2; shift 2 ;;
    --run-dir) run_dir=$2; shift 2 ;;
    --run-id) run_id=$2; shift 2 ;;
    --port) port=$2; shift 2 ;;
    --metrics-port) metrics_port=$2; shift 2 ;;
    --prometheus-port) prom_port=$2; shift 2 ;;
    --max-restarts) max_restarts=$2; shift 2 ;;
    --) shift; extra=("$@"); break ;;
    -h|--help) sed -n '2,24p' "$0"; exit 0 ;;
    *) echo "local.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
case "$actors" in ''|*[!0-9]*) echo "local.sh: --actors needs a number" >&2; exit 2 ;; esac
case "$max_restarts" in ''|*[!0-9]*) echo "local.sh: --max-restarts needs a number" >&2; exit 2 ;; esac
run="$run_dir/$run_id"
pids="$run/pids"
roles="$run/roles"

armada=${ARMADA:-$root/target/release/armada}
if [ "$cmd" = start ] && [ ! -x "$armada" ]; then
  echo "building $armada ..." >&2
  (cd "$root" && cargo build --release --quiet)
fi

alive() { kill -0 "$1" 2>/dev/null; }

stop_all() {
  [ -f "$pids" ] || { echo "nothing to stop in $run"; return 0; }
  # Reverse start order: actors, learner, replay (then prometheus).
  for role in actor learner replay prometheus; do
    while read -r name pid; do
      case "$name" in "$role"*) ;; *) continue ;; esac
      alive "$pid" && kill -TERM "$pid" 2>/dev/null || true
    done < "$pids"
    while read -r name pid; do
      case "$name" in "$role"*) ;; *) continue ;; esac
      for _ in $(seq 1 300); do alive "$pid" || break; sleep 0.1; done
      if alive "$pid"; then
        echo "$name ($pid) did not stop; killing" >&2
        kill -KILL "$pid" 2>/dev/null || true
        [ -f "$roles/$name.pid" ] && kill -KILL "$(cat "$roles/$name.pid")" 2>/dev/null || true
      fi
      echo "stopped $name"
    done < "$pids"
  done
  rm -f "$pids" "$roles"/*.pid
}

status() {
  [ -f "$pids" ] || { echo "no local run in $run"; return 1; }
  while read -r name pid; do
    child=$pid
    [ -f "$roles/$name.pid" ] && child=$(cat "$roles/$name.pid")
    if alive "$child"; then s=running; elif alive "$pid"; then s=restarting; else s=exited; fi
    pid=$child
    restarts=$(cat "$roles/$name.restarts" 2>/dev/null || echo 0)
    printf '%-12s pid %-8s %-8s restarts %s\n' "$name" "$pid" "$s" "$restarts"
  done < "$pids"
  "$armada" --run-id "$run_id" --metrics-addr "" --bus-mode client --connect "tcp/127.0.0.1:$port" status || true
}

case "$cmd" in
  stop) stop_all; exit 0 ;;
  status) status; exit $? ;;
esac

if [ -f "$pids" ]; then
  while read -r _ pid; do
    if alive "$pid"; then echo "local.sh: a run is already active in $run (deploy/local.sh stop first)" >&2; exit 1; fi
  done < "$pids"
fi
mkdir -p "$run/logs" "$roles"
: > "$pids"
rm -f "$roles"/*
common=(--task "$task" --run-id "$run_id" --run-dir "$run_dir")
targets=()

# Each role runs under deploy/supervise.sh: restarted after an abnormal exit with a
# doubling delay, at most $max_restarts times; TERM stops the role (TERM to it, then
# wait: the learner writes its checkpoint) and its supervisor.
supervise() { # name args...
  local name=$1; shift
  exec "$here/supervise.sh" --state "$roles" --max-restarts "$max_restarts" \
    --log "$run/logs/$name.log" "$name" -- "$armada" "$@"
}

start() { # name metrics-port args...
  local name=$1 mport=$2; shift 2
  : > "$run/logs/$name.log"
  supervise "$name" "${common[@]}" --metrics-addr "127.0.0.1:$mport" "$@" "${extra[@]}" &
  echo "$name $!" >> "$pids"
  targets+=("127.0.0.1:$mport")
  for _ in $(seq 1 50); do [ -f "$roles/$name.pid" ] && break; sleep 0.1; done
  printf '%-10s pid %-7s log %s  metrics http://127.0.0.1:%s/metrics\n' "$name" "$(cat "$roles/$name.pid" 2>/dev/null)" "$run/logs/$name.log" "$mport"
}
trap 'echo; echo "stopping ..."; stop_all; exit 0' INT TERM

# The replay is the Zenoh router of the run and the others are its clients, so it
# forwards weights (learner → actors), queries and liveliness between them. (Peers that
# do not listen could not mesh with each other, and a router does not forward between
# peers.)
start replay "$metrics_port" --bus-mode router --listen "tcp/127.0.0.1:$port" replay
sleep 1
start learner $((metrics_port + 1)) --bus-mode client --connect "tcp/127.0.0.1:$port" learner
for i in $(seq 0 $((actors - 1))); do
  start "actor-$i" $((metrics_port + 2 + i)) --bus-mode client --connect "tcp/127.0.0.1:$port" actor --index "$i"
done

if command -v prometheus >/dev/null 2>&1; then
  list=$(printf "'%s', " "${targets[@]}"); list="[${list%, }]"
  sed "s|__TARGETS__|$list|" "$here/prometheus.yml" > "$run/prometheus.yml"
  prometheus --config.file "$run/prometheus.yml" --storage.tsdb.path "$run/prometheus" \
    --web.listen-address "127.0.0.1:$prom_port" > "$run/logs/prometheus.log" 2>&1 &
  echo "prometheus $!" >> "$pids"
  echo "prometheus pid $! at http://127.0.0.1:$prom_port (config $run/prometheus.yml)"
else
  echo "(no prometheus binary on PATH: apt install prometheus to get one started here)"
fi
echo "run folder $run; stop with Ctrl-C or deploy/local.sh stop --run-dir $run_dir --run-id $run_id"

# Follow the learner's progress (updates/s, loss, weights version: its own line every
# 10 s) and each actor's until Ctrl-C or every armada process has exited.
while true; do
  sleep 10
  # `deploy/local.sh stop` from another shell removed the pids file.
  [ -f "$pids" ] || { echo "stopped by deploy/local.sh stop"; exit 0; }
  any=0
  while read -r name pid; do
    case "$name" in prometheus) continue ;; esac
    alive "$pid" && any=1
  done < "$pids"
  if [ "$any" = 0 ]; then
    # Every armada process has ended by itself (e.g. ARMADA_SMOKE_SECONDS): report how.
    rc=0
    while read -r name pid; do
      case "$name" in prometheus) continue ;; esac
      if ! wait "$pid" 2>/dev/null; then echo "$name exited with an error; see $run/logs/$name.log" >&2; rc=1; fi
    done < "$pids"
    echo "every process has exited; see $run/logs"
    stop_all
    exit "$rc"
  fi
  line=$(grep -a '^learner \[' "$run/logs/learner.log" 2>/dev/null | tail -n 1 || true)
  echo "${line:-learner [$task] no update yet}"
  for i in $(seq 0 $((actors - 1))); do
    line=$(grep -a '^actor-[0-9]* ' "$run/logs/actor-$i.log" 2>/dev/null | tail -n 1 || true)
    [ -n "$line" ] && echo "$line"
  done
done
