#!/usr/bin/env bash
# Runs a command (a benchmark, a timed run) and then prints how much CPU time the hypervisor
# withheld from this virtual machine meanwhile: the `steal` field of the `cpu` line of
# /proc/stat (all CPUs together, in USER_HZ ticks of 1/100 s). A wall time measured while
# steal was high is longer than the code's own cost.
#   bash scripts/with-steal.sh cargo bench --bench closed_loop
set -euo pipefail
steal() { awk '/^cpu /{ print $9 + 0 }' /proc/stat 2>/dev/null || echo 0; }
before=$(steal)
start=$(date +%s.%N)
status=0
"$@" || status=$?
after=$(steal)
end=$(date +%s.%N)
awk -v b="$before" -v a="$after" -v s="$start" -v e="$end" 'BEGIN {
  printf "with-steal: %.2f s of CPU time stolen during %.1f s of wall time\n", (a - b) / 100, e - s
}' >&2
exit "$status"
