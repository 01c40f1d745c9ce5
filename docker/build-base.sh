#!/usr/bin/env bash
# Build a local Debian bookworm base image with Python 3.11 (debootstrap + docker import), for machines that
# reach no image registry. The root file system is cached as a tarball, so a rerun only imports it.
#
#   docker/build-base.sh [TAG]        # default TAG fcsim-base:bookworm; prints the tag on stdout
#
# Environment: FCSIM_DOCKER_CACHE (default .cache/docker in the repository) holds base-bookworm.tar;
# DEBIAN_MIRROR (default http://deb.debian.org/debian). Needs root and debootstrap for the first build.
set -euo pipefail
cd "$(dirname "$0")/.."
tag=${1:-fcsim-base:bookworm}
cache=${FCSIM_DOCKER_CACHE:-$PWD/.cache/docker}
mirror=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
tarball=$cache/base-bookworm.tar
say() { echo "build-base: $*" >&2; }

if docker image inspect "$tag" >/dev/null 2>&1; then
    say "$tag already in the daemon"
    echo "$tag"
    exit 0
fi
if [[ ! -s $tarball ]]; then
    command -v debootstrap >/dev/null || { say "debootstrap is not installed (apt-get install debootstrap)"; exit 1; }
    mkdir -p "$cache"
    root=$(mktemp -d "$cache/rootfs.XXXXXX")
    trap 'rm -rf "$root"' EXIT
    say "debootstrap bookworm (minbase + python3, python3-venv) into $root: a few minutes, once"
    started=$SECONDS
    debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates \
        bookworm "$root" "$mirror" >"$cache/debootstrap.log" 2>&1 \
        || { say "debootstrap failed; see $cache/debootstrap.log"; exit 1; }
    # What a container does not need: package lists, caches, documentation.
    rm -rf "$root"/var/lib/apt/lists/* "$root"/var/cache/apt/*.bin "$root"/var/cache/apt/archives/*.deb \
        "$root"/usr/share/doc/* "$root"/usr/share/man/* "$root"/usr/share/locale/*
    tar -C "$root" --numeric-owner -cf "$tarball.part" .
    mv "$tarball.part" "$tarball"
    say "root file system cached in $tarball ($(du -h "$tarball" | cut -f1), $((SECONDS - started)) s)"
fi
say "docker import $tarball as $tag"
docker import --change 'CMD ["/bin/bash"]' "$tarball" "$tag" >/dev/null
echo "$tag"
