#!/bin/sh
# Build and run the BVH crate benchmark on one pinned core; arguments go to the benchmark
# (--mesh SOURCE ... --size WxH --rounds N). The `speed` branch (or $SPEED_REF), when the
# repository has it, is traced too: its tree is extracted into target/lagrt-speed.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
export CARGO_TARGET_DIR="$here/target"
ref=${SPEED_REF:-speed}
features=""
tree=HEAD
if git -C "$here" rev-parse -q --verify "$ref^{commit}" >/dev/null; then
    tree=$ref
    features="--features speed"
    echo "lagrt speed = $ref at $(git -C "$here" rev-parse --short "$ref")" >&2
fi
# Cargo reads the optional dependency's manifest even with the feature off, so the folder
# is always laid (from HEAD when there is no such branch; then it is not compiled).
# Laid again only when the commit changed, so an unchanged tree is not rebuilt.
commit=$(git -C "$here" rev-parse "$tree")
if [ "$(cat "$here/target/lagrt-speed/.commit" 2>/dev/null)" != "$commit" ]; then
    rm -rf "$here/target/lagrt-speed"
    mkdir -p "$here/target/lagrt-speed"
    git -C "$here" archive "$commit" | tar -x -C "$here/target/lagrt-speed"
    # A second package named lagrt needs its own version to sit in one lockfile.
    sed -i '0,/^version = .*/s//version = "0.1.0-speed"/' "$here/target/lagrt-speed/Cargo.toml"
    echo "$commit" >"$here/target/lagrt-speed/.commit"
fi
echo "lagrt main = $(git -C "$here" rev-parse --short HEAD)" >&2
cargo build --release --manifest-path "$here/Cargo.toml" $features
taskset -c 1 "$CARGO_TARGET_DIR/release/bvh-crates" "$@"
