#!/usr/bin/env bash
# Install the Debian/Ubuntu packages of .ci/apt-packages.txt that are missing.
#
#   scripts/sysdeps.sh [--check] [LIST]
#
# Installs with apt-get when run as root, or with sudo when that works without a password.
# Otherwise, or with --check, it installs nothing and prints one line naming the missing
# packages and the command to run; it exits 1 when a [required] package is missing and 0
# when only [optional] ones are (the tests that need them skip).
# On a system without dpkg it says it cannot check and exits 0.
set -euo pipefail
check_only=0
if [ "${1:-}" = "--check" ]; then check_only=1; shift; fi
list="${1:-$(dirname "$0")/../.ci/apt-packages.txt}"
if [ ! -r "$list" ]; then
    echo "sysdeps: cannot read the package list $list" >&2
    exit 2
fi
if ! command -v dpkg-query >/dev/null 2>&1; then
    echo "sysdeps: not a Debian/Ubuntu system: cannot check the system packages in $list; install their equivalents yourself" >&2
    exit 0
fi

required=() optional=() group=required
while IFS= read -r line || [ -n "$line" ]; do
    line="${line%%[[:space:]]}"
    case "$line" in
        "# [required]"*) group=required ;;
        "# [optional]"*) group=optional ;;
        ""|"#"*) ;;
        *)
            status="$(dpkg-query -W -f='${Status}' "$line" 2>/dev/null || true)"
            if [ "$status" != "install ok installed" ]; then
                if [ "$group" = required ]; then required+=("$line"); else optional+=("$line"); fi
            fi ;;
    esac
done < "$list"
missing=("${required[@]}" "${optional[@]}")
[ "${#missing[@]}" -eq 0 ] && exit 0

if [ "$check_only" -eq 0 ]; then
    if [ "$(id -u)" = "0" ]; then
        as=()
    elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
        as=(sudo -n)
    else
        as=(none)
    fi
    if [ "${as[*]:-}" != "none" ]; then
        echo "sysdeps: installing ${missing[*]}" >&2
        export DEBIAN_FRONTEND=noninteractive
        "${as[@]}" apt-get update -qq
        "${as[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
        exit 0
    fi
fi

if [ "${#required[@]}" -gt 0 ]; then
    echo "sysdeps: missing system packages: ${missing[*]}; run: sudo apt-get install -y ${missing[*]}  (or: sudo make sysdeps)" >&2
    exit 1
fi
echo "sysdeps: missing optional system packages (their tests will skip): ${optional[*]}; to add them run: sudo apt-get install -y ${optional[*]}" >&2
exit 0
