#!/usr/bin/env bash
# A training lane: runs `python -m tools <line>` for each line of results/queue/pending.txt, one
# at a time, on one thread. Several lanes can share the queue. The queue is committed with the
# results, because a session can end without warning and a new one starts from a clean clone:
# a lane's claim (results/queue/running-<lane>.txt) stays until its line has finished, so a
# line cut off is run again by the next lane of that name (done folds are skipped, and a fold
# cut off goes on from its checkpoint where runs/ survived). A line that fails moves to
# failed.txt with its exit status; the log is runs/lane-<lane>.log. The lane commits results/
# (records and queue) and nothing else, once a row's lines have all finished and when the
# queue is empty: one commit per row, not per record. A line whose records were not committed
# stays in the committed queue, so a clean clone runs it again.
# Two lanes whose lines need the same run (ensembles scored from a member whose weights were
# lost) do not both train it: the second waits for the first (`member_lock`, tools/fold_runs.py).
# Edit the queue by hand only under the lanes' lock: flock runs/queue.lock $EDITOR ....
#
#   tools/lane.sh A &   tools/lane.sh B &
set -uo pipefail
# A queue line is split into arguments but never globbed.
set -f
cd "$(dirname "$0")/.."
lane=${1:?usage: tools/lane.sh LANE_NAME}
dir=results/queue
claim=$dir/running-$lane.txt
# A fresh checkout has no venv yet: without this check every line would fail at once and the
# whole queue would drain into failed.txt. It comes before anything is written.
if ! .venv/bin/python -c 'import torch' > /dev/null 2>&1; then
    echo "lane $lane: .venv/bin/python cannot import torch; set up the venv first (README)" >&2
    exit 1
fi
mkdir -p runs "$dir"
touch "$dir/pending.txt"
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} MKL_NUM_THREADS=${MKL_NUM_THREADS:-1}
log=runs/lane-$lane.log
# The lanes' lock, held while a lane takes a line or commits.
exec 9> runs/queue.lock

# A queue line's row: the line without its folds (a row of the page is a variant, recipe and
# seeds over its folds).
row_of() { sed -E 's/[[:space:]]+--splits([[:space:]]+|=)[^[:space:]]+//g' <<< "$1"; }

# Commit results/ (records and queue) and nothing else, under the lock. Nothing staged: another
# lane's commit took it. A commit that fails (another git command holding the index) leaves the
# records in the tree for the next commit; say so rather than stop the lane.
commit_results() {
    git add -A results
    if ! git diff --cached --quiet -- results; then
        local what=results
        if git diff --cached --quiet -- results ":(exclude)$dir"; then what=queue; fi
        if ! git commit -q -m "$what: $1 (lane $lane)" -- results >> "$log" 2>&1; then
            echo "$(date -u +%FT%TZ) commit failed after: $1" >> "$dir/failed.txt"
        fi
    fi
}

while true; do
    if [ ! -s "$claim" ]; then
        # Take the head line under the lock, so two lanes never take the same one.
        flock 9
        line=$(grep -v '^[[:space:]]*\(#.*\)\?$' "$dir/pending.txt" | head -n 1)
        if [ -n "$line" ]; then
            printf '%s\n' "$line" > "$claim"
            # Exactly one copy, compared as text (awk -v would read backslash escapes in it).
            l="$line" awk 'done || $0 != ENVIRON["l"] { print; next } { done = 1 }' "$dir/pending.txt" > "$dir/pending.tmp"
            mv "$dir/pending.tmp" "$dir/pending.txt"
        fi
        flock -u 9
        if [ -z "$line" ]; then
            echo "$(date -u +%FT%TZ) lane $lane: queue empty" >> "$log"
            flock 9
            commit_results "the queue's stop"
            flock -u 9
            exit 0
        fi
    fi
    line=$(cat "$claim")
    echo "$(date -u +%FT%TZ) lane $lane: $line" >> "$log"
    # shellcheck disable=SC2086  # a queue line is the tool's arguments, split on spaces
    .venv/bin/python -m tools $line >> "$log" 2>&1
    rc=$?
    # Killed (by a signal, or the session's end): keep the claim, for the next lane of this name.
    if [ "$rc" -ge 128 ]; then exit "$rc"; fi
    if [ "$rc" -ne 0 ]; then
        echo "$(date -u +%FT%TZ) exit $rc: $line" >> "$dir/failed.txt"
    fi
    flock 9
    rm -f "$claim"
    # Records are committed in batches: once no line of this one's row (the line less its
    # --splits) is queued or claimed by any lane, and when the queue is empty, not
    # after every line. A session that ends first leaves them in the tree, for its own commit.
    row=$(row_of "$line")
    # (set -f: no glob; find lists the claims.)
    # (An echo between: a hand-edited queue may lack its last newline.)
    left=$( { cat "$dir/pending.txt"; echo; find "$dir" -maxdepth 1 -name 'running-*.txt' -exec cat {} +; } | grep -v '^[[:space:]]*\(#.*\)\?$' | while IFS= read -r l; do row_of "$l"; done | grep -cxF -- "$row")
    if [ "$left" -eq 0 ]; then commit_results "$row finished"; fi
    flock -u 9
done
