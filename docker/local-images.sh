#!/usr/bin/env bash
# The base images docker/Dockerfile and docker/zenohd.Dockerfile take, made on a machine that
# reaches no container registry, from what it does reach: a Debian bookworm root filesystem made
# with debootstrap (Debian's mirror) and imported, and for the build stage the same with gcc and
# the host's Rust toolchain copied in. Each image is made once per machine and reused (delete it
# to make it again). Prints the build arguments that select them:
#
#   eval "$(docker/local-images.sh)"   # sets MLUAS_DOCKER_BUILD_ARGS
#   docker build $MLUAS_DOCKER_BUILD_ARGS -f docker/Dockerfile -t mluas-server .
#
# Needs root (debootstrap), debootstrap itself (apt-get install debootstrap) and a Rust toolchain.
set -euo pipefail
cd "$(dirname "$0")/.."

suite=bookworm
mirror=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
debian=mluas-local/debian:$suite
toolchain=$(rustc --version | awk '{print $2}')
rust=mluas-local/rust:$toolchain-$suite
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

have() { docker image inspect "$1" >/dev/null 2>&1; }

# A root filesystem of Debian $suite with the packages $1 (comma-separated, may be empty), then
# $3 run on its folder, imported as image $2 with the `--change`s that follow.
image() {
    local include=$1 name=$2 then=$3 dir="$work/rootfs"
    shift 3
    command -v debootstrap >/dev/null || { echo "debootstrap is missing: apt-get install debootstrap" >&2; exit 1; }
    rm -rf "$dir"
    debootstrap --variant=minbase ${include:+--include="$include"} "$suite" "$dir" "$mirror" >&2
    rm -rf "$dir"/var/lib/apt/lists/* "$dir"/var/cache/apt/archives/*.deb
    # The host's own certificate authorities (a TLS-inspecting egress proxy's among them), so the
    # images reach crates.io wherever the host does; Debian's ca-certificates adds them to its bundle.
    mkdir -p "$dir/usr/local/share/ca-certificates"
    cp /usr/local/share/ca-certificates/*.crt "$dir/usr/local/share/ca-certificates/" 2>/dev/null || true
    if [[ -x "$dir/usr/sbin/update-ca-certificates" ]]; then chroot "$dir" update-ca-certificates >&2; fi
    $then "$dir"
    tar -C "$dir" --numeric-owner -c . | docker import "$@" --change 'CMD ["bash"]' - "$name" >&2
    rm -rf "$dir"
}

# As Debian's slim images are: no documentation, manual pages or translations, now or from
# packages installed later.
slim() {
    mkdir -p "$1/etc/dpkg/dpkg.cfg.d"
    printf '%s\n' 'path-exclude /usr/share/doc/*' 'path-include /usr/share/doc/*/copyright' \
        'path-exclude /usr/share/man/*' 'path-exclude /usr/share/info/*' 'path-exclude /usr/share/locale/*' \
        >"$1/etc/dpkg/dpkg.cfg.d/slim"
    find "$1/usr/share/doc" -mindepth 1 -not -name copyright -not -type d -delete
    rm -rf "$1/usr/share/man" "$1/usr/share/info" "$1/usr/share/locale"
    # apt keeps no downloaded package once installed (Debian's images' docker-clean).
    printf '%s\n' 'DPkg::Post-Invoke { "rm -f /var/cache/apt/archives/*.deb /var/cache/apt/*.bin || true"; };' \
        'APT::Update::Post-Invoke { "rm -f /var/cache/apt/archives/*.deb /var/cache/apt/*.bin || true"; };' \
        'Dir::Cache::pkgcache ""; Dir::Cache::srcpkgcache "";' >"$1/etc/apt/apt.conf.d/docker-clean"
}

# The host's toolchain at /usr/local/rust, with cargo's home at /usr/local/cargo (as the rust
# images have it).
toolchain() {
    mkdir -p "$1/usr/local/rust" "$1/usr/local/cargo/bin"
    cp -a "$(rustc --print sysroot)/." "$1/usr/local/rust/"
    for tool in cargo rustc rustdoc; do ln -sf ../../rust/bin/$tool "$1/usr/local/cargo/bin/$tool"; done
}

have "$debian" || image "" "$debian" slim
have "$rust" || image "gcc,libc6-dev,pkg-config,ca-certificates,curl,git" "$rust" toolchain \
    --change 'ENV PATH=/usr/local/cargo/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'ENV CARGO_HOME=/usr/local/cargo'

echo "MLUAS_DOCKER_BUILD_ARGS='--build-arg RUST_IMAGE=$rust --build-arg RUN_IMAGE=$debian'"
