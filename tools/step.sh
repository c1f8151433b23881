#!/usr/bin/env bash
# One set-up step of `make demo` / `make test`, said before and timed after:
#
#   tools/step.sh 'LABEL' COMMAND [ARG...]
#
# prints "==> LABEL ..." before COMMAND and "==> LABEL: done in N s" (or "failed after N s,
# exit status S") after it, so that no minute of the set-up passes in silence.  COMMAND's own
# output goes through unchanged; its exit status is this script's.
set -u
label=$1
shift
echo "==> $label ..."
start=$(date +%s)
"$@"
status=$?
elapsed=$(( $(date +%s) - start ))
if [ "$status" -eq 0 ]; then
    echo "==> $label: done in ${elapsed} s"
else
    echo "==> $label: failed after ${elapsed} s, exit status $status" >&2
fi
exit "$status"
