# Step bookkeeping for .ci/run, sourced by it (and by tests/test_ci.py).
#
# Each step runs as a plain command whose own exit status is recorded: no `( ... ) || x`,
# inside which bash ignores `set -e` and a subshell's status is only its last command's.
# A failed step does not stop the others (each Python's suite still runs), but it makes
# the run fail: ci_finish exits non-zero if any step failed or none ran.

ci_failed=()
ci_ran=0

ci_step() {  # $1 = a name for the log; the rest is the command
  local name=$1; shift
  local start=$SECONDS rc=0
  echo "== $name"
  "$@" || rc=$?
  ci_ran=$((ci_ran + 1))
  if [ "$rc" -ne 0 ]; then
    ci_failed+=("$name (exit $rc)")
    echo "== FAILED: $name (exit $rc, $((SECONDS - start)) s)"
  else
    echo "== ok: $name ($((SECONDS - start)) s)"
  fi
}

ci_finish() {
  if [ "$ci_ran" -eq 0 ]; then echo "== no step ran"; exit 1; fi
  if [ "${#ci_failed[@]}" -gt 0 ]; then
    echo "== CI failed: ${#ci_failed[@]} of $ci_ran steps"
    printf '   - %s\n' "${ci_failed[@]}"
    exit 1
  fi
  echo "== CI passed: $ci_ran steps"
  exit 0
}
