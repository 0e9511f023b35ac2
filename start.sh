#!/usr/bin/env bash
# Install telesar into .venv (first run only, ~2 min, with pip's progress shown) and start
# the console at http://127.0.0.1:8000/.
#
# ./start.sh [telesar serve options]      serve in this terminal (Ctrl-C stops it)
# ./start.sh --background [options]       serve in the background: log in .telesar.log,
#                                         process id in .telesar.pid (stop: kill "$(cat .telesar.pid)")
set -euo pipefail
cd "$(dirname "$0")"
background=0
if [ "${1:-}" = "--background" ]; then
  background=1
  shift
fi
if [ ! -x .venv/bin/telesar ]; then
  echo "start.sh: first run: creating .venv and installing telesar and its dependencies (a few minutes)..." >&2
  python3 -m venv .venv
  .venv/bin/python -m pip install --progress-bar on --upgrade pip
  .venv/bin/python -m pip install --progress-bar on -e ".[test]"
  echo "start.sh: installed." >&2
fi
if [ "$background" = 1 ]; then
  nohup .venv/bin/telesar serve "$@" > .telesar.log 2>&1 &
  echo $! > .telesar.pid
  echo "start.sh: serving in the background (pid $(cat .telesar.pid), log .telesar.log); stop with: kill \"\$(cat .telesar.pid)\"" >&2
  exit 0
fi
echo "start.sh: serving in this terminal; Ctrl-C stops it (or use ./start.sh --background)" >&2
exec .venv/bin/telesar serve "$@"
