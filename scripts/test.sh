#!/usr/bin/env bash
# The test command: installs what the tests need (the rerun CLI, to verify recordings
# with the official tool), builds the binaries the end-to-end tests run, runs every test.
set -euo pipefail
cd "$(dirname "$0")/.."

venv="${CMM_VENV:-$HOME/.cache/cmm-loop-venv}"
if [ ! -x "$venv/bin/rerun" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet rerun-sdk==0.36.3
fi
"$venv/bin/rerun" analytics disable > /dev/null 2>&1 || true
export PATH="$venv/bin:$PATH"
# The network tests (tests/zenoh.rs, bench --netns) make network namespaces and veth
# pairs with iproute2 and drop packets with nftables, as root; only root installs them
# (as any other user those tests are skipped, each with one line). The secure-link tests
# make their certificates with openssl (scripts/make-certs.sh; Debian has it by default).
for tool in ip:iproute2 nft:nftables openssl:openssl; do
    if [ "$(id -u)" = 0 ] && ! command -v "${tool%%:*}" > /dev/null; then
        apt-get install -y -qq "${tool#*:}" > /dev/null 2>&1 ||
            { apt-get update -qq && apt-get install -y -qq "${tool#*:}" > /dev/null; }
    fi
done

# Habits first (seconds): formatting, then clippy with warnings as errors (the
# workspace lints include clippy::undocumented_unsafe_blocks).
cargo fmt --all --check
# --all-targets: build with the same feature set as `cargo test` (dev-dependencies
# included), so the dependencies are compiled once and the binaries the end-to-end
# tests run are the ones the tests were built with.
cargo build --release --workspace --all-targets --locked
cargo clippy --release --workspace --all-targets --locked -- -D warnings
# Tests that need root print `skipped: TEST needs root (WHY)` when run by another user.
log="$(mktemp)"
trap 'rm -f "$log"' EXIT
cargo test --release --workspace --locked 2>&1 | tee "$log"
echo "$(grep -c '^skipped: ' "$log" || true) tests skipped (each named above with why; as root none is)"
