#!/usr/bin/env bash
# Mutation testing of the model ring (igen_cli/model/**) with mutmut. Not part of CI.
#
# Why and how: a physics test is only worth something if breaking the physics turns it red. mutmut
# rewrites igen_cli/model one small change at a time (an operator, a constant, an index) and runs the
# physics tests against each "mutant"; a mutant that leaves them green "survives" and names a
# missing check (or is equivalent: the change cannot alter a result).
#
# * The run happens in a scratch copy of the tracked files (MUTATION_DIR, default
#   /tmp/igen-mutation), so the worktree gets no mutants/ directory and no config of mutmut's.
# * The compiled kernels (igen_cli/model/compiled/kernels.py) are plain functions compiled at the
#   end of their module, so mutmut (which skips decorated functions) mutates them too; they run as
#   Python under NUMBA_DISABLE_JIT=1 (the physics tests then take ~40 s instead of ~25 s: no JIT).
# * Tests: the physics oracles and the kernel-vs-reference tests (TESTS below), fail-fast.
# * nice -n 19 (NICE) and JOBS=1 worker by default: the machine is shared.
#
# Usage:  benchmarks/mutation_model.sh                       every mutant (~4900; hours on 2 shared cores)
#         benchmarks/mutation_model.sh 'igen_cli.model.dynamics*'   the mutants of some functions
#         KEEP=1 NAMES_FILE=names.txt benchmarks/mutation_model.sh  reuse $MUTATION_DIR (mutants,
#             stats, results so far) and run the mutants listed in the file, e.g. a random sample
#             drawn from `python -m mutmut results --all true` there
#         JOBS=2 MUTATION_DIR=/tmp/m benchmarks/mutation_model.sh
# Output: the counts and the score over the mutants checked, and every survivor's diff in
# $MUTATION_DIR/survivors.txt. mutmut runs the mutants whose tests are fastest first, so the score of
# a run stopped early is biased toward those: give a random sample instead (NAMES_FILE).
set -euo pipefail

repo=$(git -C "$(dirname "$0")" rev-parse --show-toplevel)
work=${MUTATION_DIR:-/tmp/igen-mutation}
jobs=${JOBS:-1}
python=${PYTHON:-$repo/.venv/bin/python}
TESTS=${TESTS:-"tests/test_physics_laws.py tests/test_physics_pinocchio.py tests/test_physics_symbolic.py tests/test_fast_kernel.py tests/test_model_tree.py tests/test_contract.py::test_model_facade_names_its_backends"}

if [[ -z "${KEEP:-}" ]]; then
rm -rf "$work"
mkdir -p "$work"
(cd "$repo" && git ls-files -z | xargs -0 tar -cf -) | tar -xf - -C "$work"

{
    echo "[mutmut]"
    echo "source_paths = igen_cli"
    echo "only_mutate = igen_cli/model/*"
    echo "also_copy ="
    for p in plugins devices scenarios benchmarks; do echo "    $p"; done
    echo "pytest_add_cli_args ="
    for a in -x -q -p no:cacheprovider; do echo "    $a"; done
    echo "pytest_add_cli_args_test_selection ="
    for t in $TESTS; do echo "    $t"; done
} > "$work/setup.cfg"
# mutmut reads [tool.mutmut] from pyproject.toml first: make sure it finds only setup.cfg's
sed -i '/^\[tool.mutmut\]/,/^\[/d' "$work/pyproject.toml"
fi

cd "$work"
export NUMBA_DISABLE_JIT=1 PYTHONDONTWRITEBYTECODE=1
start=$(date +%s)
names=("$@")
rm -f sample.txt
if [[ -n "${NAMES_FILE:-}" ]]; then
    mapfile -t names < "$NAMES_FILE"
    printf '%s\n' "${names[@]}" > sample.txt
fi
nice -n "${NICE:-19}" "$python" -m mutmut run --max-children "$jobs" "${names[@]}" || true
echo "wall time: $(( $(date +%s) - start )) s"
"$python" -m mutmut results --all true > results.txt 2>&1 || true
"$python" - <<'PY'
import collections, math, os, re
wanted = set(open("sample.txt").read().split()) if os.path.exists("sample.txt") else None
counts = collections.Counter()
for line in open("results.txt"):
    m = re.match(r"\s*(\S+__mutmut_\d+): (.+)$", line)
    if m and (wanted is None or m.group(1) in wanted) and m.group(2).strip() != "not checked":
        counts[m.group(2).strip()] += 1
killed = counts.get("killed", 0)
total = sum(counts.values())
print(dict(counts))
p = killed / max(total, 1)
half = 1.96 * math.sqrt(p * (1 - p) / max(total, 1))
print(f"mutation score: {killed}/{total} killed = {p:.1%} (+- {half:.1%}, 95 %, if a random sample)")
PY
: > survivors.txt
for m in $(grep -E ": survived$" results.txt | sed 's/: survived$//'); do
    "$python" -m mutmut show "$m" >> survivors.txt 2>&1 || true
done
echo "survivors' diffs: $work/survivors.txt"
