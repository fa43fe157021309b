#!/usr/bin/env bash
# shellcheck disable=SC2317  # (whole file) the step functions are called indirectly, through step()
# Replay docker/Dockerfile's steps in a Debian unstable chroot, for a machine without a Docker
# engine (CI has none). As root:
#
#     docker/replay-debian.sh [extra pytest args...]
#
# Steps, each timed, in the order of the Dockerfile:
#   1. build (debootstrap --variant=minbase sid) or reuse the root $SID_ROOT (default /tmp/pfemx-sid);
#   2. apt-get install the packages named in the Dockerfile's `RUN apt-get install` (read from the
#      Dockerfile; skipped when all are already installed);
#   3. copy the project's tracked files (`git ls-files` of this checkout, as they are in the work
#      tree) into the root's WORKDIR, replacing the previous copy (a .dockerignore'd `COPY . /work`);
#   4. run the Dockerfile's other RUN steps (pip install + import check) in WORKDIR with `sh -c`,
#      exactly as written, in a clean environment holding the Dockerfile's ENV;
#   5. run the Dockerfile's CMD (the test suite) in WORKDIR, followed by this script's arguments.
# /proc, /dev (+ a fresh tmpfs on /dev/shm, like Docker's) and /sys (read-only) are mounted for the
# run and unmounted on exit; the root stays for the next run. Exit code: the first failing step's.
#
# Time, on 2 cores: building the root ~10 min (debootstrap ~2 min, apt install ~8 min; 3.8 GB),
# pip install ~10 s, the suite ~40 min (measured 38 min on a machine shared with other runs).
# A re-run reuses the root (no debootstrap, no apt) and takes about the suite's time.
#
# Environment:
#   SID_ROOT    the chroot (default /tmp/pfemx-sid)
#   MIRROR      Debian archive for debootstrap (default: the first URIs: of this host's apt sources)
#   SHM_SIZE    size of the root's /dev/shm (default 64m, Docker's default)
#   KEEP_GOING  1: run the suite even if a RUN step failed (the exit code stays the failing step's)
#   TEST_ENV    extra VAR=value words for the suite only, e.g. TEST_ENV=PYTHONSAFEPATH=1
# Apt inside the root uses -o Acquire::Check-Valid-Until=false (snapshot mirrors have stale Release
# files). The Dockerfile's `rm -rf /var/lib/apt/lists/*` is not replayed, so the root stays reusable.
set -euo pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
DOCKERFILE=$HERE/Dockerfile
REPO=$(git -C "$HERE" rev-parse --show-toplevel)
ROOT=${SID_ROOT:-/tmp/pfemx-sid}
ROOT=${ROOT%/}
SHM_SIZE=${SHM_SIZE:-64m}
KEEP_GOING=${KEEP_GOING:-0}
read -ra TEST_ENV <<<"${TEST_ENV:-}"
APT_OPTS=(-o Acquire::Check-Valid-Until=false)

die() { echo "replay-debian: $*" >&2; exit 2; }
[ "$(id -u)" = 0 ] || die "must run as root (debootstrap, mount, chroot)"
case "$ROOT" in /?*) ;; *) die "SID_ROOT must be an absolute path other than /";; esac

# ---- the Dockerfile, one instruction per line -----------------------------------------------------
# Comment lines dropped, "\<newline>" continuations joined as Docker joins them (nothing inserted).
instructions() { grep -v '^[[:space:]]*#' "$DOCKERFILE" | sed -e ':a' -e '/\\$/{N;s/\\\n//;ba}' | grep -v '^[[:space:]]*$'; }
instr() { instructions | sed -n "s/^[[:space:]]*$1[[:space:]]\+//p"; }   # arguments of instruction $1

# ENV: only the KEY=value form without quotes or spaces in values is understood.
ENV_VARS=() ENV_WORD='^[A-Za-z_][A-Za-z0-9_]*=[^"'"'"'$]*$'
while read -r line; do
    read -ra words <<<"$line"
    for w in "${words[@]}"; do
        [[ $w =~ $ENV_WORD ]] || die "ENV word too complex for this script: $w"
        ENV_VARS+=("$w")
    done
done < <(instr ENV)
WORKDIR=$(instr WORKDIR | tail -n1)
[ -n "$WORKDIR" ] || WORKDIR=/
[ "$(instr COPY)" = ". $WORKDIR" ] || die "expected the Dockerfile's COPY to be '. $WORKDIR', got '$(instr COPY)'"

mapfile -t RUNS < <(instr RUN)
APT_RUN=() OTHER_RUNS=()
for r in "${RUNS[@]}"; do
    [[ $r == \[* ]] && die "exec-form RUN not supported: $r"
    if [[ $r == *"apt-get install"* ]]; then APT_RUN+=("$r"); else OTHER_RUNS+=("$r"); fi
done
[ "${#APT_RUN[@]}" = 1 ] || die "expected exactly one RUN with apt-get install, found ${#APT_RUN[@]}"
# The words after "apt-get install" up to the first "&&" or ";": options (-y, --no-install-recommends) and packages.
APT_INSTALL_OPTS=() APT_PKGS=()
read -ra APT_WORDS < <(sed -e 's/.*apt-get install//' -e 's/&&.*//' -e 's/;.*//' <<<"${APT_RUN[0]}")
for w in "${APT_WORDS[@]}"; do
    if [[ $w == -* ]]; then APT_INSTALL_OPTS+=("$w"); else APT_PKGS+=("$w"); fi
done
[ "${#APT_PKGS[@]}" -gt 0 ] || die "no packages found in: ${APT_RUN[0]}"
CMD_JSON=$(instr CMD | tail -n1)
[[ $CMD_JSON == \[* ]] || die "expected an exec-form (JSON) CMD, got: $CMD_JSON"

# ---- running steps --------------------------------------------------------------------------------
FIRST_RC=0
step() {   # step NAME COMMAND... : run, time, record the first failure
    local name=$1 t0=$SECONDS rc=0; shift
    echo "==== [replay-debian] $name"
    "$@" || rc=$?
    echo "==== [replay-debian] $name: exit $rc, $((SECONDS - t0)) s"
    [ "$rc" = 0 ] || [ "$FIRST_RC" != 0 ] || FIRST_RC=$rc
    return "$rc"
}
finish() { echo "==== [replay-debian] done: exit $FIRST_RC"; exit "$FIRST_RC"; }
# A clean environment as in a container: Docker's PATH and HOME, plus the Dockerfile's ENV.
in_root() { chroot "$ROOT" /usr/bin/env -i PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
                HOME=/root HOSTNAME=pfemx-replay "${ENV_VARS[@]}" "$@"; }

# ---- 1. the root ----------------------------------------------------------------------------------
STAMP=$ROOT/.pfemx-replay-debootstrapped
bootstrap() {
    local mirror=${MIRROR:-$(awk '/^URIs:/{print $2; exit}' /etc/apt/sources.list.d/*.sources 2>/dev/null || true)}
    [ -n "$mirror" ] || mirror=$(awk '/^deb /{print $2; exit}' /etc/apt/sources.list 2>/dev/null || true)
    [ -n "$mirror" ] || die "set MIRROR to a Debian archive URL"
    command -v debootstrap >/dev/null || apt-get install -y -q debootstrap || return
    if [ -d "$ROOT" ] && [ -n "$(ls -A "$ROOT")" ]; then
        findmnt -rn -o TARGET | grep -q "^$ROOT/" && die "$ROOT is half-built and has mounts under it"
        [ -d "$ROOT/debootstrap" ] || die "$ROOT exists, is not empty and was not built by this script"
        echo "removing the interrupted debootstrap in $ROOT"
        rm -rf --one-file-system "$ROOT"
    fi
    debootstrap --variant=minbase sid "$ROOT" "$mirror" || return
    touch "$STAMP"
}
if [ -e "$STAMP" ]; then echo "==== [replay-debian] reusing $ROOT"; else step "debootstrap sid into $ROOT" bootstrap || finish; fi

MOUNTED=()
cleanup() {
    local i
    for ((i = ${#MOUNTED[@]} - 1; i >= 0; i--)); do
        umount "${MOUNTED[i]}" 2>/dev/null || umount -l "${MOUNTED[i]}" || echo "could not unmount ${MOUNTED[i]}" >&2
    done
}
trap cleanup EXIT
mount_once() {   # mount_once TARGET MOUNT-ARGS... : mount unless something is mounted there already
    mountpoint -q "$1" && return 0
    mount "${@:2}" "$1"
    MOUNTED+=("$1")
}
mount_once "$ROOT/proc" --bind /proc
mount_once "$ROOT/dev" --bind /dev
mount_once "$ROOT/dev/shm" -t tmpfs -o "size=$SHM_SIZE,mode=1777,nosuid,nodev" shm
mount_once "$ROOT/sys" -o bind,ro /sys   # hwloc (Open MPI) reads the topology there

# ---- 2. apt packages ------------------------------------------------------------------------------
all_installed() {
    local p
    for p in "${APT_PKGS[@]}"; do
        # shellcheck disable=SC2016  # a dpkg-query format, not a shell expansion
        [ "$(chroot "$ROOT" dpkg-query -W -f='${db:Status-Abbrev}' "$p" 2>/dev/null)" = "ii " ] || return 1
    done
}
apt_install() { in_root apt-get "${APT_OPTS[@]}" update && in_root apt-get "${APT_OPTS[@]}" install "${APT_INSTALL_OPTS[@]}" "${APT_PKGS[@]}"; }
if all_installed; then
    echo "==== [replay-debian] already installed: ${APT_PKGS[*]}"
else
    step "apt-get install ${APT_INSTALL_OPTS[*]} ${APT_PKGS[*]}" apt_install || finish
fi

# ---- 3. COPY . $WORKDIR: the tracked files, as in the work tree --------------------------------------
copy_project() {
    # (called in step's "||" context, where set -e does not apply: every command is checked)
    rm -rf --one-file-system "${ROOT:?}$WORKDIR" && mkdir -p "$ROOT$WORKDIR" || return
    # tracked files that still exist (a tracked file deleted in the work tree is not copied)
    (cd "$REPO" && git ls-files -z | while IFS= read -r -d '' f; do
        if [ -e "$f" ] || [ -L "$f" ]; then printf '%s\0' "$f"; fi
    done | tar --null -T - -cf -) | tar -xf - -C "$ROOT$WORKDIR" || return
    echo "copied $(cd "$ROOT$WORKDIR" && find . -type f -o -type l | wc -l) files from $REPO"
}
step "COPY . $WORKDIR" copy_project || finish

# ---- 4. the other RUN steps, exactly as written -------------------------------------------------------
for r in "${OTHER_RUNS[@]}"; do
    echo "RUN $r"
    # shellcheck disable=SC2016
    step "RUN (in $WORKDIR)" in_root /bin/sh -c 'cd "$0" && exec /bin/sh -c "$1"' "$WORKDIR" "$r" \
        || [ "$KEEP_GOING" = 1 ] || finish
done

# ---- 5. CMD + extra pytest args ----------------------------------------------------------------------
mapfile -d '' -t CMD < <(in_root python3 -c 'import json, sys; sys.stdout.write("\0".join(json.loads(sys.argv[1])))' "$CMD_JSON")
[ "${#CMD[@]}" -gt 0 ] || die "could not parse CMD: $CMD_JSON"
echo "CMD ${CMD[*]} $*${TEST_ENV[*]:+   (with ${TEST_ENV[*]})}"
# shellcheck disable=SC2016
step "CMD (in $WORKDIR)" in_root "${TEST_ENV[@]}" /bin/sh -c 'cd "$0" && exec "$@"' "$WORKDIR" "${CMD[@]}" "$@" || true
finish
