#!/usr/bin/env bash
# Build the `uavirs-learner` and `uavirs-worker` images from local material only.
#
# No registry is needed: the images are `FROM scratch` and hold the release binaries plus
# exactly the shared libraries `ldd` lists for them (and the dynamic loader), so a fresh
# clone with a Rust toolchain and a Docker engine is enough. Users with a registry can build
# the same images the ordinary way with deploy/Dockerfile.debian (see docs/notes/deploy.md).
#
# Usage: deploy/build-images.sh            (builds the binaries with cargo if needed)
# Environment:
#   UAVIRS_TAG         image tag (default: latest)
#   UAVIRS_SKIP_CARGO  set to 1 to use target/release/{learner,worker} as they are
#   UAVIRS_STRIP       set to 0 to keep the debug line tables in the images' binaries
#   CARGO              cargo executable (default: cargo)
set -euo pipefail

repo=$(cd "$(dirname "$0")/.." && pwd)
tag=${UAVIRS_TAG:-latest}
ctx="$repo/target/deploy/context"
rootfs="$ctx/rootfs"
# The unprivileged user the containers run as; /data (the checkpoint volume) belongs to it.
uid=10001

log() { printf 'build-images: %s\n' "$*" >&2; }

# Whether target/release/{learner,worker} exist and are newer than every source and manifest.
# `cargo build --bin ...` after CI's `cargo test --workspace` is not a no-op: without the
# tests' dev-dependencies the features unify differently and the whole tree recompiles.
binaries_fresh() {
    local bin
    for bin in learner worker; do
        [[ -x "$repo/target/release/$bin" ]] || return 1
        [[ -z "$(cd "$repo" && find crates proto Cargo.toml Cargo.lock -newer "target/release/$bin" \
            -not -path '*/target/*' -not -path '*/__pycache__/*' -print -quit)" ]] || return 1
    done
}

build_binaries() {
    if [[ "${UAVIRS_SKIP_CARGO:-0}" == 1 ]]; then
        log "UAVIRS_SKIP_CARGO=1: using the existing release binaries"
    elif binaries_fresh; then
        log "release binaries newer than every source file: using them"
    else
        (cd "$repo" && "${CARGO:-cargo}" build --release --bin learner --bin worker)
    fi
    for bin in learner worker; do
        [[ -x "$repo/target/release/$bin" ]] || {
            log "missing $repo/target/release/$bin"
            exit 1
        }
    done
}

# The absolute paths of the shared objects (and the loader) a dynamic executable needs;
# nothing for a static one.
shared_objects() {
    local out
    if ! out=$(ldd "$1" 2>&1); then
        case "$out" in
        *"not a dynamic executable"* | *"statically linked"*) return 0 ;;
        *) log "ldd $1 failed: $out"; exit 1 ;;
        esac
    fi
    if grep -q 'not found' <<<"$out"; then
        log "unresolved libraries for $1:"$'\n'"$out"
        exit 1
    fi
    awk '{ for (i = 1; i <= NF; i++) if ($i ~ /^\//) print $i }' <<<"$out"
}

copy_into_rootfs() {
    local src=$1
    mkdir -p "$rootfs$(dirname "$src")"
    # -L: the loader and libraries are often symlinks; the image needs the files.
    cp -L "$src" "$rootfs$src"
}

# The release profile keeps line tables (`debug = "line-tables-only"`), ~90 % of the file;
# images ship without them but keep the symbols, so backtraces still name functions.
strip_debug_info() {
    if [[ "${UAVIRS_STRIP:-1}" == 1 ]] && command -v strip >/dev/null; then
        strip --strip-debug "$1"
    fi
}

stage_rootfs() {
    rm -rf "$ctx"
    mkdir -p "$rootfs"/{etc,tmp,usr/local/bin} "$ctx/bin" "$ctx/data"
    chmod 1777 "$rootfs/tmp"
    local lib libc_dir
    for bin in learner worker; do
        cp "$repo/target/release/$bin" "$ctx/bin/$bin"
        strip_debug_info "$ctx/bin/$bin"
        for lib in $(shared_objects "$repo/target/release/$bin"); do
            copy_into_rootfs "$lib"
        done
    done
    # glibc resolves host names through NSS modules chosen by /etc/nsswitch.conf. Since
    # glibc 2.34 the files and dns modules live inside libc.so.6, but older releases ship
    # them separately: copy them when they exist so `learner` (the compose service name,
    # answered by Docker's embedded DNS) resolves either way.
    libc_dir=$(dirname "$(shared_objects "$repo/target/release/learner" | grep '/libc\.so' | head -n1)")
    for lib in "$libc_dir"/libnss_files.so.2 "$libc_dir"/libnss_dns.so.2 "$libc_dir"/libresolv.so.2; do
        [[ -e "$lib" ]] && copy_into_rootfs "$lib"
    done
    printf 'hosts: files dns\n' >"$rootfs/etc/nsswitch.conf"
    printf 'root:x:0:0:root:/:/nonexistent\nuavirs:x:%d:%d:uavirs:/data:/nonexistent\n' \
        "$uid" "$uid" >"$rootfs/etc/passwd"
    printf 'root:x:0:\nuavirs:x:%d:\n' "$uid" >"$rootfs/etc/group"
    cp "$repo/deploy/Dockerfile" "$ctx/Dockerfile"
}

build_image() {
    local target=$1 revision out previous
    revision=$(git -C "$repo" rev-parse --short HEAD 2>/dev/null || echo unknown)
    previous=$(docker image inspect -f '{{.Id}}' "uavirs-$target:$tag" 2>/dev/null || true)
    log "building uavirs-$target:$tag"
    # Quiet on success (the legacy builder's deprecation notice is noise here), the whole
    # output on failure.
    if ! out=$(docker build --target "$target" \
        --label "org.opencontainers.image.revision=$revision" \
        --tag "uavirs-$target:$tag" "$ctx" 2>&1); then
        printf '%s\n' "$out" >&2
        log "docker build of uavirs-$target failed"
        exit 1
    fi
    # The image this build replaced is left untagged: remove it unless something still uses it.
    if [[ -n "$previous" && "$previous" != "$(docker image inspect -f '{{.Id}}' "uavirs-$target:$tag")" ]]; then
        docker image rm "$previous" >/dev/null 2>&1 || true
    fi
}

build_binaries
stage_rootfs
build_image learner
build_image worker
docker image ls --filter "reference=uavirs-*:$tag"
