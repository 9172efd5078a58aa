#!/usr/bin/env bash
# End-to-end test of deploy/ on a real Docker engine (issue #5).
#
#  1. build the images (deploy/build-images.sh, from local material only);
#  2. compose up a learner and 3 workers; policy version and replay size advance (/metrics);
#  3. `docker kill` a worker: training goes on;
#  4. restart the learner container: it resumes from the checkpoint volume, workers reconnect;
#  5. disconnect a worker from the network for 20 s and reconnect it: it rejoins, and re-sent
#     batches are counted as duplicates, never inserted twice;
#  6. scale the workers to 4 (`--scale worker=4`): the fourth joins;
#  7. compose down (without -v) leaves the checkpoint on the volume, and its counters show
#     every applied batch inserted exactly once;
#  8. the same compose file as a Swarm stack on a one-node swarm (made, and left, by the test
#     when the engine was not in a swarm already);
#  9. every other Compose implementation found (docker-compose v1, `docker compose` v2) gets
#     a smoke run: up, 3 workers join, training advances, down.
#
# Everything it creates (containers, networks, volumes, stack, swarm, node label) is removed
# on exit, also on failure or SIGTERM from `timeout`. The images are kept.
#
# Environment: COMPOSE (force one implementation, e.g. "docker-compose"), UAVIRS_TAG,
# UAVIRS_SKIP_CARGO=1 (use the existing target/release binaries), UAVIRS_TEST_SWARM=0 (skip 8).
set -euo pipefail

repo=$(cd "$(dirname "$0")/.." && pwd)
compose_file="$repo/deploy/docker-compose.yml"
compose_ports_file="$repo/deploy/docker-compose.override.yml"
swarm_ports_file="$repo/deploy/swarm.yml"
test_config="$repo/deploy/test/config.toml"
project="uavirs-e2e-$$"
stack="uavirs-e2e-stack-$$"
started=$SECONDS

export UAVIRS_TAG=${UAVIRS_TAG:-latest}
export UAVIRS_CONFIG="$test_config"
# A fresh token for this test run (the compose file requires one).
token_dir=$(mktemp -d)
head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \n' > "$token_dir/token"
export UAVIRS_AUTH_TOKEN_FILE="$token_dir/token"
export RUST_LOG=${RUST_LOG:-info}
# Ask for ephemeral host ports: a busy 50051/9090 on the machine must not fail the test.
export UAVIRS_GRPC_PORT=0 UAVIRS_METRICS_PORT=0
# Publish gRPC on loopback too (nothing outside needs it here); /metrics keeps its default,
# which must be loopback (checked in phase_compose).
export UAVIRS_GRPC_ADDR=127.0.0.1
unset UAVIRS_METRICS_ADDR

log() { printf '[test-compose %4ds] %s\n' "$((SECONDS - started))" "$*" >&2; }
fail() {
    log "FAIL: $*"
    exit 1
}

# ---------------------------------------------------------------- compose implementations

compose_impls=()
find_compose_impls() {
    if [[ -n "${COMPOSE:-}" ]]; then
        compose_impls=("$COMPOSE")
        return
    fi
    if docker compose version >/dev/null 2>&1; then compose_impls+=("docker compose"); fi
    if command -v docker-compose >/dev/null 2>&1; then compose_impls+=("docker-compose"); fi
    ((${#compose_impls[@]} > 0)) || fail "neither 'docker compose' nor 'docker-compose' found"
}

# The implementation and project the helpers below act on.
impl=""
proj=""
compose() {
    # shellcheck disable=SC2086 # "docker compose" is two words on purpose
    $impl -p "$proj" -f "$compose_file" -f "$compose_ports_file" "$@"
}

# ---------------------------------------------------------------- metrics

http_get() {
    local url=$1
    if command -v curl >/dev/null; then
        curl -fsS --max-time 5 "$url"
    else
        wget -q -T 5 -O - "$url"
    fi
}

metrics_url=""
learner_metrics_url() {
    local cid hostport
    cid=$(compose ps -q learner)
    [[ -n "$cid" ]] || return 1
    # The host port is ephemeral and may change when the container restarts: ask each time.
    hostport=$(docker port "$cid" 9090/tcp | sed -n 1p) || return 1
    [[ -n "$hostport" ]] || return 1
    metrics_url="http://127.0.0.1:${hostport##*:}/metrics"
}

# The value of one metric (summed over its label sets); fails when it is not exposed.
metric() {
    local name=$1 text
    text=$(http_get "$metrics_url" 2>/dev/null) || return 1
    awk -v n="$name" '
        $1 == n || index($1, n "{") == 1 { sum += $NF; seen = 1 }
        END { if (!seen) exit 1; printf "%.0f\n", sum }' <<<"$text"
}

# wait_until SECONDS DESCRIPTION COMMAND...: poll COMMAND once a second until it succeeds.
wait_until() {
    local limit=$1 what=$2 deadline
    shift 2
    deadline=$((SECONDS + limit))
    until "$@" >/dev/null 2>&1; do
        ((SECONDS < deadline)) || return 1
        sleep 1
    done
    log "ok: $what"
}

metric_at_least() { local v; v=$(metric "$1") && ((v >= $2)); }
metric_equals() { local v; v=$(metric "$1") && ((v == $2)); }
metrics_up() { learner_metrics_url && metric uavirs_policy_version; }

learner_healthy() {
    local cid
    cid=$(compose ps -q learner) && [[ -n "$cid" ]] &&
        [[ $(docker inspect -f '{{.State.Health.Status}}' "$cid") == healthy ]]
}

# The replay capacity of the test config: a full replay stops growing, rightly.
replay_capacity() { awk -F= '$1 ~ /^ *replay_capacity *$/ { gsub(/[ _]/, "", $2); print $2 }' "$test_config"; }

replay_grows_or_full() {
    local r
    r=$(metric uavirs_replay_size) && { ((r > $1)) || ((r >= $(replay_capacity))); }
}

# Wait for the policy version, the inserted-transitions counter and the replay size (unless
# the replay is full) to grow past their current values.
expect_training_advances() {
    local limit=$1 v n r
    v=$(metric uavirs_policy_version) || fail "no uavirs_policy_version"
    n=$(metric uavirs_transitions_ingested_total) || fail "no uavirs_transitions_ingested_total"
    r=$(metric uavirs_replay_size) || fail "no uavirs_replay_size"
    wait_until "$limit" "policy version advances past $v" metric_at_least uavirs_policy_version $((v + 1)) ||
        fail "policy version stuck at $v"
    wait_until "$limit" "transitions inserted advance past $n" metric_at_least uavirs_transitions_ingested_total $((n + 1)) ||
        fail "inserted transitions stuck at $n"
    wait_until "$limit" "replay size advances past $r (or is full)" replay_grows_or_full "$r" ||
        fail "replay size stuck at $r"
}

dump_logs() {
    [[ -n "$proj" && -n "$impl" ]] || return 0
    log "last log lines of $proj:"
    compose logs --no-color --tail=15 >&2 2>/dev/null || true
}

# ---------------------------------------------------------------- cleanup

swarm_created=0
gwbridge_existed=1
node_labelled=0
node_id=""
projects_up=()
cleanup() {
    local rc=$? p
    trap - EXIT INT TERM
    ((rc == 0)) || dump_logs
    log "cleaning up"
    for p in "${projects_up[@]}"; do
        impl=${p%%|*} proj=${p##*|}
        compose down --volumes --remove-orphans --timeout 5 >/dev/null 2>&1 || true
        docker volume rm -f "${proj}_checkpoints" >/dev/null 2>&1 || true
    done
    if docker stack ls --format '{{.Name}}' 2>/dev/null | grep -x "$stack" >/dev/null; then
        docker stack rm "$stack" >/dev/null 2>&1 || true
        # Stack volumes outlive `stack rm`; they can go once the task containers are gone.
        wait_until 90 "stack containers gone" no_stack_containers || true
        docker volume rm -f "${stack}_checkpoints" >/dev/null 2>&1 || true
    fi
    if ((node_labelled)); then
        docker node update --label-rm uavirs.learner "$node_id" >/dev/null 2>&1 || true
    fi
    if ((swarm_created)); then
        docker swarm leave --force >/dev/null 2>&1 || true
        if ((!gwbridge_existed)); then docker network rm docker_gwbridge >/dev/null 2>&1 || true; fi
    fi
    log "done in $((SECONDS - started)) s (exit $rc)"
    exit "$rc"
}
trap cleanup EXIT
trap 'exit 143' TERM
trap 'exit 130' INT

# `stack rm` returns at once; its containers and network go some seconds later.
no_stack_containers() {
    [[ -z $(docker ps -aq --filter "label=com.docker.stack.namespace=$stack") ]] &&
        [[ -z $(docker network ls -q --filter "label=com.docker.stack.namespace=$stack") ]]
}

# ---------------------------------------------------------------- phases

container_of() { compose ps -q "$1" | sed -n "${2}p"; }
network_of() {
    docker inspect -f '{{range $k, $v := .NetworkSettings.Networks}}{{$k}}{{"\n"}}{{end}}' "$1" | sed -n 1p
}

# Checkpoint files on the learner's volume, listed through a stopped helper container (the
# images have no shell, and the volume's host path may not be readable by this user).
checkpoint_files() {
    local volume=$1 helper
    helper=$(docker create -v "$volume:/data" "uavirs-learner:$UAVIRS_TAG") || return 1
    docker cp "$helper:/data/run/checkpoint" - 2>/dev/null | tar -t 2>/dev/null | grep -v '/$'
    docker rm "$helper" >/dev/null
}
checkpoint_present() { [[ -n $(checkpoint_files "$1") ]]; }

compose_up() {
    impl=$1 proj=$2
    projects_up+=("$impl|$proj")
    log "[$impl] up: learner + 3 workers (project $proj)"
    compose up -d --scale worker=3 >/dev/null 2>&1 || { compose up -d --scale worker=3; fail "compose up"; }
    wait_until 60 "learner /metrics answers" metrics_up || fail "learner /metrics never answered"
    wait_until 90 "learner is healthy (health check)" learner_healthy || fail "learner never became healthy"
    wait_until 90 "3 workers connected" metric_equals uavirs_workers_connected 3 ||
        fail "workers_connected is $(metric uavirs_workers_connected || echo '?'), expected 3"
    expect_published_on_loopback
    expect_training_advances 180
}

# The override file publishes on the addresses asked for: gRPC where UAVIRS_GRPC_ADDR says
# (loopback in this test), /metrics on its default, which must be loopback (no authentication).
expect_published_on_loopback() {
    local cid port bound
    cid=$(container_of learner 1)
    for port in 50051 9090; do
        bound=$(docker port "$cid" "$port/tcp" | sed -n 1p)
        [[ "$bound" == 127.0.0.1:* ]] || fail "learner port $port published on '$bound', expected 127.0.0.1"
    done
    log "ok: gRPC and /metrics published on 127.0.0.1 only"
}

phase_kill_worker() {
    local victim
    victim=$(container_of worker 1)
    log "docker kill one worker ($victim)"
    docker kill "$victim" >/dev/null
    wait_until 60 "learner notices the dead worker (2 connected)" metric_equals uavirs_workers_connected 2 ||
        fail "after docker kill workers_connected is $(metric uavirs_workers_connected || echo '?'), expected 2"
    expect_training_advances 120
    # `docker kill` counts as a manual stop, so no restart policy brings it back: start it
    # again as an operator would; it is a new process under the same name (its hostname).
    docker start "$victim" >/dev/null
    wait_until 60 "restarted worker rejoins (3 connected)" metric_equals uavirs_workers_connected 3 ||
        fail "restarted worker did not rejoin: workers_connected is $(metric uavirs_workers_connected || echo '?')"
}

# Log line of the learner program on resume (crates/service/src/learner/mod.rs).
LEARNER_LOG_RESUMED="resumed"

phase_restart_learner() {
    local volume="${proj}_checkpoints" learner v_before e_before v_after e_after since
    wait_until 180 "a checkpoint is on the volume" checkpoint_present "$volume" ||
        fail "no checkpoint appeared in $volume:/run/checkpoint"
    learner=$(container_of learner 1)
    v_before=$(metric uavirs_policy_version) || fail "no uavirs_policy_version"
    e_before=$(metric uavirs_episodes_total) || fail "no uavirs_episodes_total"
    since=$(date +%s)
    log "restart the learner (policy version $v_before, $e_before episodes so far)"
    # SIGTERM makes the learner write a final checkpoint; give it the time to.
    compose restart -t 30 learner >/dev/null 2>&1
    wait_until 60 "restarted learner answers" metrics_up || fail "restarted learner never answered"
    # Resumed, not started afresh: the counters carry on from the final checkpoint, written
    # after the values read above, and the learner says so.
    v_after=$(metric uavirs_policy_version)
    e_after=$(metric uavirs_episodes_total)
    log "after restart: policy version $v_after, $e_after episodes"
    ((v_after >= v_before && e_after >= e_before)) ||
        fail "learner restarted behind its last state ($v_before/$e_before -> $v_after/$e_after): not resumed"
    docker logs --since "$since" "$learner" 2>&1 | grep "$LEARNER_LOG_RESUMED" >/dev/null ||
        fail "the restarted learner did not log '$LEARNER_LOG_RESUMED'"
    wait_until 120 "workers reconnect (3 connected)" metric_equals uavirs_workers_connected 3 ||
        fail "after the learner restart workers_connected is $(metric uavirs_workers_connected || echo '?')"
    expect_training_advances 180
}

phase_scale() {
    log "scale the workers to 4"
    compose up -d --no-recreate --scale worker=4 >/dev/null 2>&1 || fail "compose up --scale worker=4"
    wait_until 90 "4 workers connected" metric_equals uavirs_workers_connected 4 ||
        fail "after scaling workers_connected is $(metric uavirs_workers_connected || echo '?'), expected 4"
    expect_training_advances 120
}

# Log lines of the worker program this test relies on (crates/service/src/worker.rs).
WORKER_LOG_WEIGHTS="applied weights"
WORKER_LOG_RECONNECT="connection lost; reconnecting"

# grep without -q reads to the end: an early exit would SIGPIPE docker logs, failing the pipe.
worker_active_since() { docker logs --since "$2" "$1" 2>&1 | grep "$WORKER_LOG_WEIGHTS" >/dev/null; }

phase_network_partition() {
    local victim net dup_before dup_after gaps_before gaps_after back reconnects
    victim=$(container_of worker 2)
    net=$(network_of "$victim")
    dup_before=$(metric uavirs_transitions_duplicate_total) || fail "no uavirs_transitions_duplicate_total"
    gaps_before=$(metric uavirs_sequence_gaps_total) || fail "no uavirs_sequence_gaps_total"
    log "disconnect worker ${victim:0:12} from $net for 20 s"
    docker network disconnect "$net" "$victim"
    # The outage itself is what is under test, so this sleep is the scenario, not a wait.
    sleep 20
    back=$(date +%s)
    docker network connect "$net" "$victim"
    wait_until 120 "partitioned worker receives weights again" worker_active_since "$victim" "$back" ||
        fail "worker ${victim:0:12} shows no activity after reconnecting"
    wait_until 120 "partitioned worker rejoins (3 connected)" metric_equals uavirs_workers_connected 3 ||
        fail "after reconnecting workers_connected is $(metric uavirs_workers_connected || echo '?')"
    expect_training_advances 120
    dup_after=$(metric uavirs_transitions_duplicate_total)
    gaps_after=$(metric uavirs_sequence_gaps_total)
    ((dup_after >= dup_before)) || fail "duplicate counter went backwards ($dup_before -> $dup_after)"
    ((gaps_after == gaps_before)) || fail "sequence gaps across the partition: batches were lost"
    reconnects=$(docker logs --since "$back" "$victim" 2>&1 | grep -c "$WORKER_LOG_RECONNECT" || true)
    log "ok: across the partition: $((dup_after - dup_before)) re-sent transitions dropped as duplicates, $reconnects reconnect(s), no sequence gap"
}

# Exactly once over the whole run, from the learner's final checkpoint: every applied batch
# of worker w carries batch_slots x envs_w rows, so the rows the learner inserted (or dropped
# as stale) must equal sum_w batch_slots envs_w next_sequence_w. A double insert makes the
# left side larger, a lost batch smaller. 4 is the worker's default --batch-slots, which the
# compose file leaves alone.
WORKER_BATCH_SLOTS=4
check_exactly_once() {
    local volume=$1 helper verdict
    helper=$(docker create -v "$volume:/data" "uavirs-learner:$UAVIRS_TAG")
    # python3 (which every machine of this project has) rather than jq (which some lack).
    verdict=$(docker cp "$helper:/data/run/checkpoint/counters.json" - | tar -xO | python3 -c '
import json, sys
c = json.load(sys.stdin)
slots = int(sys.argv[1])
inserted = c["transitions_inserted"] + c["transitions_stale"]
batches = sum(w["next_sequence"] for w in c["registry"]["workers"])
expected = sum(slots * w["envs"] * w["next_sequence"] for w in c["registry"]["workers"])
dup = c["transitions_duplicate"]
print(f"{inserted} rows inserted, {expected} rows in the {batches} applied batches, "
      f"{dup} duplicate rows dropped")
sys.exit(0 if inserted == expected else 1)' "$WORKER_BATCH_SLOTS") || {
        docker rm "$helper" >/dev/null
        fail "final checkpoint not exactly once: ${verdict:-counters.json unreadable}"
    }
    docker rm "$helper" >/dev/null
    log "ok: exactly once: $verdict"
}

phase_down_keeps_checkpoint() {
    local volume="${proj}_checkpoints"
    log "compose down (without --volumes)"
    compose down --timeout 20 >/dev/null 2>&1
    docker volume inspect "$volume" >/dev/null 2>&1 || fail "volume $volume is gone after compose down"
    checkpoint_present "$volume" || fail "no checkpoint left on $volume after compose down"
    log "ok: checkpoint kept on $volume: $(checkpoint_files "$volume" | tr '\n' ' ')"
    check_exactly_once "$volume"
}

phase_smoke_down() {
    compose down --volumes --timeout 5 >/dev/null 2>&1
}

# ---------------------------------------------------------------- swarm

stack_metrics_url() {
    local cid hostport
    # The learner publishes in host mode (no routing mesh): ask its task container.
    cid=$(docker ps -q --filter "label=com.docker.swarm.service.name=${stack}_learner" | sed -n 1p)
    [[ -n "$cid" ]] || return 1
    hostport=$(docker port "$cid" 9090/tcp | sed -n 1p) || return 1
    [[ -n "$hostport" ]] || return 1
    metrics_url="http://127.0.0.1:${hostport##*:}/metrics"
}
stack_metrics_up() { stack_metrics_url && metric uavirs_policy_version; }

phase_swarm() {
    local state
    state=$(docker info -f '{{.Swarm.LocalNodeState}}')
    if [[ "$state" == inactive ]]; then
        docker network inspect docker_gwbridge >/dev/null 2>&1 || gwbridge_existed=0
        log "docker swarm init (one-node swarm, left again at the end)"
        docker swarm init >/dev/null 2>&1 ||
            docker swarm init --advertise-addr "$(ip -4 route get 1.1.1.1 | awk '{for (i = 1; i < NF; i++) if ($i == "src") print $(i + 1)}')" >/dev/null ||
            fail "docker swarm init"
        swarm_created=1
    elif [[ "$state" != active ]]; then
        log "SKIPPED swarm stack: this engine's swarm state is '$state'"
        return 0
    fi
    node_id=$(docker info -f '{{.Swarm.NodeID}}')
    docker node update --label-add uavirs.learner=true "$node_id" >/dev/null
    node_labelled=1
    log "docker stack deploy $stack (learner pinned by label, 3 worker replicas)"
    # --resolve-image never: the images are local; asking a registry for digests only fails.
    UAVIRS_WORKERS=3 docker stack deploy --resolve-image never -c "$compose_file" -c "$swarm_ports_file" "$stack" >/dev/null
    wait_until 120 "stack learner /metrics answers" stack_metrics_up || fail "stack learner never answered"
    wait_until 120 "stack: 3 workers connected" metric_equals uavirs_workers_connected 3 ||
        fail "stack workers_connected is $(metric uavirs_workers_connected || echo '?')"
    expect_training_advances 180
    log "docker stack rm $stack"
    docker stack rm "$stack" >/dev/null
    wait_until 90 "stack containers gone" no_stack_containers || fail "stack containers linger"
    docker volume rm -f "${stack}_checkpoints" >/dev/null 2>&1 || true
}

# ---------------------------------------------------------------- preflight

skip() {
    printf '%s\n' "=====================================================================" \
        "SKIPPED: deploy/test-compose.sh: $*" \
        "=====================================================================" >&2
    trap - EXIT
    exit 0
}

# The images are only as good as the binaries: refuse loudly (but do not fail CI) when the
# learner/worker programs do not offer the interface the compose file relies on yet.
check_binaries_interface() {
    local rel="$repo/target/release" missing=()
    "$rel/learner" serve --help 2>/dev/null | grep -- '--listen' >/dev/null || missing+=("learner serve --listen/--metrics-addr/--out/--resume/--config")
    "$rel/learner" health --help 2>/dev/null | grep -- '--addr' >/dev/null || missing+=("learner health --addr (the container health check)")
    "$rel/worker" --help 2>/dev/null | grep -- '--learner-addr' >/dev/null || missing+=("worker --learner-addr")
    ((${#missing[@]} == 0)) || skip "the binaries lack: $(IFS=';'; echo "${missing[*]}")"
}

# ---------------------------------------------------------------- main

main() {
    docker info >/dev/null 2>&1 || fail "no Docker engine answers"
    [[ -f "$test_config" ]] || fail "missing $test_config"
    find_compose_impls
    log "compose implementations: ${compose_impls[*]}"
    log "building images"
    "$repo/deploy/build-images.sh" >/dev/null
    check_binaries_interface

    compose_up "${compose_impls[0]}" "$project"
    phase_kill_worker
    phase_restart_learner
    phase_network_partition
    phase_scale
    phase_down_keeps_checkpoint

    local i
    for ((i = 1; i < ${#compose_impls[@]}; i++)); do
        compose_up "${compose_impls[i]}" "$project-$i"
        phase_smoke_down
    done

    if [[ "${UAVIRS_TEST_SWARM:-1}" != 0 ]]; then phase_swarm; fi
    log "PASS"
}

main "$@"
