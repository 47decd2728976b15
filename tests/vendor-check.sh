#!/usr/bin/env bash
# vendor/ holds third-party crates as published, each with the patches its PATCH.md names; they
# are not our code and are not held to our layout rules (stage 15's file sizes). This checks
# that claim: each vendored crate equals the one on crates.io (fetched by cargo into its
# registry) with exactly its patch applied, file for file, so a change made in vendor/ by hand,
# or a patch file that no longer matches the code, fails here.
# Usage: bash tests/vendor-check.sh   (from anywhere; needs cargo, patch, diff, python3)
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for dir in vendor/*/; do
  dir=${dir%/}
  name=$(basename "$dir")
  version=$(sed -n 's/^version = "\(.*\)"$/\1/p' "$dir/Cargo.toml" | head -1)
  patches=("$dir"/*.patch)
  [ -e "${patches[0]}" ] || { echo "vendor-check: $dir has no .patch file" >&2; exit 1; }
  [ -f "$dir/PATCH.md" ] || { echo "vendor-check: $dir has no PATCH.md" >&2; exit 1; }
  # A throwaway package that depends on the published crate: cargo fetches and unpacks it.
  probe="$tmp/probe-$name"
  mkdir -p "$probe/src"
  : > "$probe/src/lib.rs"
  printf '[package]\nname = "vendor-probe"\nversion = "0.0.0"\nedition = "2021"\n\n[dependencies]\n%s = { version = "=%s", default-features = false }\n' \
    "$name" "$version" > "$probe/Cargo.toml"
  cargo fetch -q --manifest-path "$probe/Cargo.toml"
  published=$(cargo metadata -q --format-version 1 --manifest-path "$probe/Cargo.toml" |
    python3 -c 'import json, os, sys; m = json.load(sys.stdin); print(next(os.path.dirname(p["manifest_path"]) for p in m["packages"] if p["name"] == sys.argv[1]))' "$name")
  copy="$tmp/published-$name"
  cp -r "$published" "$copy"
  # What cargo adds when it unpacks, and the package's lock file: not vendored.
  rm -f "$copy/.cargo-ok" "$copy/Cargo.lock"
  for p in "${patches[@]}"; do
    (cd "$copy" && patch -p1 -s --no-backup-if-mismatch < "$root/$p") ||
      { echo "vendor-check: $p does not apply to $name $version as published" >&2; exit 1; }
  done
  if ! d=$(diff -r -x LICENSE -x PATCH.md -x '*.patch' "$copy" "$dir"); then
    echo "vendor-check: $dir is not $name $version as published plus its patch:" >&2
    echo "$d" | head -40 >&2
    exit 1
  fi
  echo "vendor-check: $dir is $name $version as published plus $(basename "${patches[@]}")"
done
