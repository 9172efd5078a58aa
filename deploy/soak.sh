#!/usr/bin/env bash
# Soak test of the training service: one learner and N workers (release binaries) for M
# minutes; the learner's resident memory, open file descriptors and progress are sampled
# once a minute and printed as a table (and written to OUT/soak.csv as they come).
#
# Usage: deploy/soak.sh [--minutes M] [--workers N] [--out DIR] [--config FILE]
# Pass/fail (printed at the end): RSS grows < 5 % from minute 5 to the end, and the open
# descriptors at the end are at most those at minute 5 (+ 4 for a checkpoint in flight).
# Build first: cargo build --release (or set UAVIRS_BIN to a directory holding the programs)
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
minutes=30 workers=4 out="" config=""
while [[ $# -gt 0 ]]; do
    case "$1" in
        --minutes) minutes="$2"; shift 2 ;;
        --workers) workers="$2"; shift 2 ;;
        --out) out="$2"; shift 2 ;;
        --config) config="$2"; shift 2 ;;
        -h|--help) sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "soak.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done
bin="${UAVIRS_BIN:-$repo/target/release}"
for b in learner worker; do
    [[ -x "$bin/$b" ]] || { echo "soak.sh: $bin/$b missing: cargo build --release -p uavirs-cli" >&2; exit 1; }
done
out="${out:-$(mktemp -d /tmp/uavirs-soak.XXXXXX)}"
mkdir -p "$out"
if [[ -z "$config" ]]; then
    # Small networks and short episodes: many episodes, checkpoints and publications per
    # minute, which is what a soak should exercise; checkpoints every 20 episodes.
    config="$out/soak.toml"
    cat > "$config" <<'EOF'
[scenario.uav]
count = 4
[scenario.episode]
slots = 50
[train]
algo = "hmca"
episodes = 100000000
hidden = 32
batch = 32
attention_dim = 16
replay_capacity = 20000
learning_starts = 256
publish_every = 20
checkpoint_every = 20
EOF
fi
pids=()
cleanup() {
    for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
    wait 2>/dev/null || true
}
trap cleanup EXIT INT TERM

port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
mport=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
"$bin/learner" serve --listen "127.0.0.1:$port" --metrics-addr "127.0.0.1:$mport" \
    --config "$config" --out "$out/run" 2> "$out/learner.log" &
learner=$!
pids+=("$learner")
for _ in $(seq 1 200); do
    grep -q "learner listening" "$out/learner.log" && break
    sleep 0.1
done
for i in $(seq 1 "$workers"); do
    "$bin/worker" --learner-addr "127.0.0.1:$port" --envs 2 --id "soak-$i" 2> "$out/worker-$i.log" &
    pids+=("$!")
done

metric() { curl -s "http://127.0.0.1:$mport/metrics" 2>/dev/null | awk -v k="$1" '$1 == k { print $2 }'; }
rss_kib() { awk '/^VmRSS:/ { print $2 }' "/proc/$learner/status"; }
fds() { ls "/proc/$learner/fd" | wc -l; }

echo "minute,rss_mib,open_fds,episodes,updates,transitions,wal_bytes" > "$out/soak.csv"
printf '%6s %9s %8s %10s %10s %12s %10s\n' minute rss_MiB fds episodes updates transitions wal_KiB
declare -a rss_at fds_at
for minute in $(seq 0 "$minutes"); do
    [[ $minute -gt 0 ]] && sleep 60
    kill -0 "$learner" 2>/dev/null || { echo "soak.sh: the learner died; see $out/learner.log" >&2; exit 1; }
    r=$(rss_kib); f=$(fds)
    e=$(metric uavirs_episodes_total); u=$(metric uavirs_updates_total)
    t=$(metric uavirs_transitions_ingested_total); w=$(metric uavirs_wal_bytes)
    rss_at[$minute]=$r; fds_at[$minute]=$f
    echo "$minute,$((r / 1024)),$f,$e,$u,$t,${w:-0}" >> "$out/soak.csv"
    printf '%6d %9.1f %8d %10s %10s %12s %10d\n' "$minute" "$(echo "$r / 1024" | bc -l)" "$f" "$e" "$u" "$t" "$(( ${w:-0} / 1024 ))"
done

base=$(( minutes >= 5 ? 5 : 0 ))
growth=$(echo "100 * (${rss_at[$minutes]} - ${rss_at[$base]}) / ${rss_at[$base]}" | bc -l)
fd_growth=$(( fds_at[minutes] - fds_at[base] ))
printf 'RSS growth from minute %d to %d: %.1f %%; open descriptors %+d\n' "$base" "$minutes" "$growth" "$fd_growth"
echo "samples: $out/soak.csv; logs: $out/*.log"
if (( $(echo "$growth < 5" | bc -l) )) && (( fd_growth <= 4 )); then
    echo "PASS"
else
    echo "FAIL"
    exit 1
fi
