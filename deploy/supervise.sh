#!/usr/bin/env bash
# Runs one command until it exits cleanly, restarting it after an abnormal exit.
#
#   deploy/supervise.sh [--state DIR] [--max-restarts N] [--log FILE] NAME -- COMMAND [ARGS...]
#
# A command that exits with a status other than 0 (a crash, a signal such as SIGKILL)
# is started again after 1 s, then 2, 4, ... up to 30 s. After N restarts (default 5;
# 0: never restart) the supervisor gives up, says so on stderr, and exits 1. A clean
# exit (status 0) ends the supervisor with status 0. SIGTERM or SIGINT to the
# supervisor is passed to the command (an armada learner then writes its checkpoint),
# waited for, and ends the supervisor with status 0.
#
# --state DIR: the live command's pid in DIR/NAME.pid and the restarts so far in
#              DIR/NAME.restarts (what `deploy/local.sh status` shows).
# --log FILE:  the command's output is appended to FILE; the supervisor's own messages
#              go to FILE and to stderr. Without it, both go to the supervisor's
#              stdout and stderr.
#
# deploy/local.sh runs every role under it; the network-namespace test
# (tests/tests/netns_fleet.rs) runs its learner under it and kills it with SIGKILL.
set -uo pipefail

usage() {
  sed -n '2,4p' "$0" | sed 's/^# \{0,1\}//' >&2
}

state="" max_restarts=5 log="" name=""
while [ $# -gt 0 ]; do
  case "$1" in
    --state) state=${2:?--state needs a folder}; shift 2 ;;
    --max-restarts) max_restarts=${2:?--max-restarts needs a number}; shift 2 ;;
    --log) log=${2:?--log needs a file}; shift 2 ;;
    --) shift; break ;;
    -h|--help) usage; exit 0 ;;
    -*) echo "supervise.sh: unknown option $1" >&2; usage; exit 2 ;;
    *) [ -z "$name" ] || { echo "supervise.sh: one NAME, then -- and the command" >&2; exit 2; }
       name=$1; shift ;;
  esac
done
if [ -z "$name" ] || [ $# -eq 0 ]; then usage; exit 2; fi
case "$max_restarts" in ''|*[!0-9]*) echo "supervise.sh: --max-restarts needs a number" >&2; exit 2 ;; esac
case "$name" in */*|.*) echo "supervise.sh: NAME must be a plain file name" >&2; exit 2 ;; esac

say() {
  if [ -n "$log" ]; then echo "supervise.sh: $*" | tee -a "$log" >&2; else echo "supervise.sh: $*" >&2; fi
}

if [ -n "$state" ]; then
  mkdir -p "$state" || exit 1
  echo 0 > "$state/$name.restarts"
fi
restarts=0 delay=1 child=""
trap 'if [ -n "$child" ]; then kill -TERM "$child" 2>/dev/null; wait "$child" 2>/dev/null; fi; exit 0' TERM INT
while true; do
  if [ -n "$log" ]; then "$@" >> "$log" 2>&1 & else "$@" & fi
  child=$!
  [ -z "$state" ] || echo "$child" > "$state/$name.pid"
  rc=0
  wait "$child" || rc=$?
  [ "$rc" = 0 ] && exit 0
  if [ "$restarts" -ge "$max_restarts" ]; then
    say "$name exited with status $rc after $restarts restart(s); giving up (--max-restarts $max_restarts)"
    exit 1
  fi
  restarts=$((restarts + 1))
  [ -z "$state" ] || echo "$restarts" > "$state/$name.restarts"
  say "$name exited with status $rc; restart $restarts of $max_restarts in ${delay} s"
  sleep "$delay" &
  wait $! 2>/dev/null
  delay=$((delay * 2 > 30 ? 30 : delay * 2))
done
