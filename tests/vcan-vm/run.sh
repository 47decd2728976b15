#!/usr/bin/env bash
# The vcan VM harness: proves the project's SocketCAN path on a real Linux kernel, on a machine
# whose own kernel has no CAN. One command, Debian packages only:
#
#   bash tests/vcan-vm/run.sh [--tests probe,drivers,bench,fault,wallbench,latency] [--timeout SECS]
#                             [--verbose] [--keep]
#
# 1. installs what is missing (qemu-system-x86, busybox-static, cpio, can-utils, iproute2) with
#    apt-get, and downloads Debian's linux-image package (the one linux-image-amd64 depends on),
#    keeping vmlinuz and the can, can-raw, can-dev and vcan modules in a cache dir
#    ($WIPCAR_VCAN_CACHE, default ~/.cache/wipcar-vcan-vm) for the next run;
# 2. builds the binaries (the ci profile, tests/ci-profile.sh) and the SocketCAN test binary that the chosen tests need;
# 3. packs them, the shared libraries ldd lists for them, ip, candump/cansend/cangen and busybox
#    (as /init's shell) into an initramfs;
# 4. boots it under qemu-system-x86_64 -accel tcg, where tests/vcan-vm/guest/init brings up vcan0
#    and runs each test, printing "WIPCAR-TEST-BEGIN name" / "WIPCAR-TEST-END name rc=N" on the
#    serial console, ships the result files out over a second serial port, and powers off;
# 5. turns the markers into an exit status, checks the result files on the host
#    (tests/vcan-vm/check.py: summary bounds, can.log identity with the host's in-process runs,
#    cantools decode of the candump logs, latency ratio),
#    prints a table of which parts ran and passed, and the guest's console on any failure.
# The whole guest run is bounded by `timeout`. Results stay in out/vcan-vm/ (ignored by git).
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
cd "$ROOT"
. tests/ci-profile.sh

ALL_TESTS="probe drivers bench fault wallbench latency"
TESTS="$ALL_TESTS"
TIMEOUT=""
VERBOSE=0
KEEP=0
while [ $# -gt 0 ]; do
  case "$1" in
    --tests) TESTS="$(echo "${2:?--tests needs a comma-separated list}" | tr ',' ' ')"; shift 2 ;;
    --timeout) TIMEOUT="${2:?--timeout needs seconds}"; shift 2 ;;
    --verbose|-v) VERBOSE=1; shift ;;
    --keep) KEEP=1; shift ;;
    -h|--help) sed -n '2,22p' "$0"; exit 0 ;;
    *) echo "vcan-vm: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
case " $TESTS " in *" latency "*)
  case " $TESTS " in *" wallbench "*) ;; *) echo "vcan-vm: --tests latency needs wallbench too (the gateway's latency comes from the wall-clock bench's bus log)" >&2; exit 2 ;; esac ;;
esac
for t in $TESTS; do
  case " $ALL_TESTS " in *" $t "*) ;; *) echo "vcan-vm: unknown test '$t' (known: $ALL_TESTS)" >&2; exit 2 ;; esac
done

start=$(date +%s)
stamp() { echo "== vcan-vm [$(( $(date +%s) - start ))s] $*"; }
die() { echo "vcan-vm: FAILED: $*" >&2; exit 1; }

CACHE="${WIPCAR_VCAN_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/wipcar-vcan-vm}"
OUT="$ROOT/out/vcan-vm"
PY="${WIPCAR_PYTHON:-}"
if [ -z "$PY" ]; then
  if [ -x "$ROOT/.venv/bin/python" ]; then PY="$ROOT/.venv/bin/python"; else PY=python3; fi
fi
SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO=sudo

# --- 1. tools and kernel -----------------------------------------------------------------------
APT_UPDATED=0
apt_update() { [ "$APT_UPDATED" = 1 ] || { $SUDO apt-get update -qq; APT_UPDATED=1; }; }
missing=""
for p in qemu-system-x86 busybox-static cpio can-utils iproute2 binutils; do
  dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"
done
if [ -n "$missing" ]; then
  stamp "installing Debian packages:$missing"
  apt_update
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null \
    || die "apt-get install$missing"
fi
for tool in qemu-system-x86_64 cpio /bin/busybox candump cansend cangen /usr/sbin/ip /usr/bin/chrt strip ldd; do
  command -v "$tool" >/dev/null || die "$tool not found after installing the Debian packages"
done
if ! "$PY" -c 'import cantools' 2>/dev/null; then
  die "$PY has no cantools (run bash tests/run-all.sh once, or set WIPCAR_PYTHON to a python with tests/python/requirements.txt)"
fi

# The kernel package: the one linux-image-amd64 depends on now (WIPCAR_VCAN_KERNEL pins one).
kernel_pkg() {
  apt-cache depends linux-image-amd64 2>/dev/null \
    | sed -n 's/^ *Depends: \(linux-image-[0-9][^ ]*-amd64\)$/\1/p' | head -n1
}
KPKG="${WIPCAR_VCAN_KERNEL:-$(kernel_pkg)}"
if [ -z "$KPKG" ]; then apt_update; KPKG="$(kernel_pkg)"; fi
if [ -z "$KPKG" ]; then
  # No apt metadata at all (offline): fall back to the newest kernel already cached.
  KPKG="$(ls -1d "$CACHE"/linux-image-*/ 2>/dev/null | sort -V | tail -n1 | xargs -r basename)"
  [ -n "$KPKG" ] || die "cannot find the kernel package: apt-cache depends linux-image-amd64 names none and the cache $CACHE is empty"
  echo "vcan-vm: warning: apt names no kernel package; using the cached $KPKG" >&2
fi
KDIR="$CACHE/$KPKG"
MODULES="net/can/can net/can/can-raw drivers/net/can/dev/can-dev drivers/net/can/vcan"
if [ ! -e "$KDIR/.complete" ]; then
  stamp "fetching $KPKG into $KDIR"
  rm -rf "$KDIR" "$KDIR.tmp"; mkdir -p "$KDIR.tmp"
  ( cd "$KDIR.tmp" && apt-get download "$KPKG" >/dev/null 2>&1 ) \
    || { apt_update; ( cd "$KDIR.tmp" && apt-get download "$KPKG" >/dev/null ); } \
    || die "apt-get download $KPKG"
  deb="$(ls "$KDIR.tmp"/*.deb)"
  patterns="./boot/vmlinuz-*"
  for m in $MODULES; do patterns="$patterns ./lib/modules/*/kernel/$m.ko*"; done
  # shellcheck disable=SC2086
  dpkg-deb --fsys-tarfile "$deb" | tar -x -C "$KDIR.tmp" --wildcards $patterns \
    || die "unpacking vmlinuz and the CAN modules from $deb"
  mkdir -p "$KDIR.tmp/modules"
  cp "$KDIR.tmp"/boot/vmlinuz-* "$KDIR.tmp/vmlinuz"
  for m in $MODULES; do
    f="$(ls "$KDIR.tmp"/lib/modules/*/kernel/"$m".ko* 2>/dev/null | head -n1)"
    [ -n "$f" ] || die "$KPKG has no $m.ko"
    name="$(basename "$m").ko"
    case "$f" in   # busybox insmod takes plain .ko: decompress here if Debian compressed them
      *.ko) cp "$f" "$KDIR.tmp/modules/$name" ;;
      *.ko.xz) xz -dc "$f" >"$KDIR.tmp/modules/$name" ;;
      *.ko.zst) zstd -qdc "$f" >"$KDIR.tmp/modules/$name" ;;
      *.ko.gz) gzip -dc "$f" >"$KDIR.tmp/modules/$name" ;;
      *) die "unknown module compression: $f" ;;
    esac
  done
  rm -rf "$KDIR.tmp/boot" "$KDIR.tmp/lib" "$deb"
  touch "$KDIR.tmp/.complete"
  mv "$KDIR.tmp" "$KDIR"
fi
stamp "kernel $KPKG (cached in $KDIR)"

# --- 2. builds ---------------------------------------------------------------------------------
rm -rf "$OUT"; mkdir -p "$OUT"
STAGE="$(mktemp -d "${TMPDIR:-/tmp}/wipcar-vcan-vm.XXXXXX")"
cleanup() { [ "$KEEP" = 1 ] && echo "vcan-vm: kept $STAGE" || rm -rf "$STAGE"; }
trap cleanup EXIT
ROOTFS="$STAGE/root"
mkdir -p "$ROOTFS"/{bin,sbin,usr/bin,usr/sbin,dev,proc,sys,tmp,out,lib/modules,wipcar/bin,wipcar/tests}

# Each part's status: "build-failed: reason" | "in-guest" -> later "passed" | "FAILED: ...".
declare -A STATUS
declare -A BUILDLOG
GUEST_TESTS=""

# cargo_exe LOG KIND ARGS...: run cargo with JSON messages, print the executables it produced.
cargo_exe() {
  local log="$1" kind="$2"; shift 2
  cargo "$@" --message-format=json-render-diagnostics >"$log.json" 2>"$log" || return 1
  "$PY" - "$log.json" "$kind" <<'EOF'
import json, sys
kind = sys.argv[2]
for line in open(sys.argv[1]):
    try:
        m = json.loads(line)
    except ValueError:
        continue
    if m.get("reason") == "compiler-artifact" and m.get("executable"):
        t = m["target"]
        if kind == "test" and m["profile"].get("test"):
            print(t["name"], m["executable"])
        elif kind == "bin" and "bin" in t["kind"]:
            print(t["name"], m["executable"])
EOF
}

need_bins=0
for t in $TESTS; do case "$t" in probe|bench|fault|wallbench|latency) need_bins=1 ;; esac; done
declare -A BIN
if [ "$need_bins" = 1 ]; then
  stamp "cargo build --profile $CI_PROFILE (wipcar-sim-ecu, wipcar-gateway, vcan_echo, vcan_log_check)"
  if lines="$(cargo_exe "$OUT/build-bins.log" bin build --profile "$CI_PROFILE" --locked \
        -p wipcar-sim-ecu --bin wipcar-sim-ecu -p wipcar-gateway --bin wipcar-gateway \
        -p wipcar-e2e --bin vcan_echo --bin vcan_log_check)"; then
    while read -r name path; do BIN[$name]="$path"; done <<<"$lines"
  else
    echo "vcan-vm: the build failed: see $OUT/build-bins.log" >&2
    tail -n 30 "$OUT/build-bins.log" >&2
  fi
fi
DRIVERS_TEST=""
case " $TESTS " in *" drivers "*)
  # The SocketCAN tests proper: drivers/tests/vcan.rs (the package's other tests need no kernel
  # CAN and run on the host; some need tools the guest has not, like python).
  stamp "cargo test -p wipcar-drivers --features vcan-tests --profile $CI_PROFILE --no-run --test vcan"
  if DRIVERS_TEST="$(cargo_exe "$OUT/build-drivers.log" test test -p wipcar-drivers \
        --features vcan-tests --profile "$CI_PROFILE" --no-run --locked --test vcan)" && [ -n "$DRIVERS_TEST" ]; then
    :
  else
    DRIVERS_TEST=""
    BUILDLOG[drivers]="$OUT/build-drivers.log"
  fi ;;
esac

# Which parts can go into the guest, and what each needs.
have_bin() { [ -n "${BIN[$1]:-}" ]; }
for t in $TESTS; do
  why=""
  case "$t" in
    probe) have_bin vcan_echo || why="vcan_echo did not build ($OUT/build-bins.log)" ;;
    drivers) [ -n "$DRIVERS_TEST" ] || why="wipcar-drivers --features vcan-tests gave no test binary ($OUT/build-drivers.log: $(grep -m1 -E '^error' "$OUT/build-drivers.log" 2>/dev/null || echo 'no error line'))" ;;
    bench|fault|wallbench)
      for b in wipcar-sim-ecu wipcar-gateway vcan_log_check; do have_bin "$b" || why="$why $b did not build;"; done
      scen="$(sh "$HERE/guest/tests/$t.sh" --scenario 2>/dev/null || true)"
      [ -n "$scen" ] && [ -f "$ROOT/$scen" ] || why="$why scenario file ${scen:-?} is missing;" ;;
    latency)
      for b in wipcar-sim-ecu wipcar-gateway vcan_echo; do have_bin "$b" || why="$why $b did not build;"; done ;;
  esac
  if [ -n "$why" ]; then STATUS[$t]="FAILED before the guest: $why"; else STATUS[$t]="in-guest"; GUEST_TESTS="$GUEST_TESTS $t"; fi
done

# --- 3. initramfs ------------------------------------------------------------------------------
# copy_elf SRC DEST: an executable, stripped, plus every shared library ldd lists and the loader.
copy_elf() {
  local src="$1" dest="$2" lib
  mkdir -p "$(dirname "$ROOTFS$dest")"
  cp -L "$src" "$ROOTFS$dest"
  strip --strip-debug "$ROOTFS$dest" 2>/dev/null || true
  for lib in $(ldd "$src" 2>/dev/null | grep -o '/[^ ]*' | sort -u); do
    [ -e "$ROOTFS$lib" ] && continue
    mkdir -p "$(dirname "$ROOTFS$lib")"
    cp -L "$lib" "$ROOTFS$lib"
  done
}
if [ -n "$GUEST_TESTS" ]; then
  stamp "packing the initramfs for:$GUEST_TESTS"
  cp /bin/busybox "$ROOTFS/bin/busybox"
  ln -s busybox "$ROOTFS/bin/sh"
  cp "$KDIR"/modules/*.ko "$ROOTFS/lib/modules/"
  copy_elf /usr/sbin/ip /usr/sbin/ip
  for tool in candump cansend cangen; do copy_elf "$(command -v $tool)" "/usr/bin/$tool"; done
  copy_elf /usr/bin/chrt /usr/bin/chrt   # util-linux (busybox has none): candump's priority
  for name in "${!BIN[@]}"; do copy_elf "${BIN[$name]}" "/wipcar/bin/$name"; done
  if [ -n "$DRIVERS_TEST" ]; then
    while read -r name path; do
      copy_elf "$path" "/wipcar/bin/drivers-test-$name"
      echo "$name" >>"$ROOTFS/wipcar/drivers-tests.list"
    done <<<"$DRIVERS_TEST"
  fi
  cp "$HERE/guest/init" "$ROOTFS/init"; chmod +x "$ROOTFS/init"
  cp "$HERE"/guest/tests/*.sh "$ROOTFS/wipcar/tests/"
  # The project's data files (DBCs, scenarios, configs, fixtures) at their repository paths under
  # /wipcar, the guest's working directory, and the same tree at the host's path $ROOT too, so a
  # test binary that opens env!("CARGO_MANIFEST_DIR")/.. files finds them.
  { git -C "$ROOT" ls-files --cached --others --exclude-standard 2>/dev/null \
      || find "$ROOT" \( -name target -o -name out -o -name .venv -o -name .git -o -name .cache \) -prune \
           -o -type f -printf '%P\n'; } \
    | grep -E '\.(dbc|toml|log|json|csv|txt|asc)$' | grep -v -E '(^|/)(Cargo\.toml|Cargo\.lock)$' \
    | while read -r f; do
        [ -f "$ROOT/$f" ] && [ "$(stat -c %s "$ROOT/$f")" -lt 1048576 ] || continue
        mkdir -p "$ROOTFS/wipcar/$(dirname "$f")"; cp "$ROOT/$f" "$ROOTFS/wipcar/$f"
      done
  mkdir -p "$ROOTFS$(dirname "$ROOT")"
  [ "$ROOT" = /wipcar ] || ln -s /wipcar "$ROOTFS$ROOT"
  echo "$GUEST_TESTS" >"$ROOTFS/wipcar/tests.list"
  ( cd "$ROOTFS" && find . | cpio -o -H newc --quiet ) >"$STAGE/initramfs.cpio"
  stamp "initramfs: $(du -m "$STAGE/initramfs.cpio" | cut -f1) MiB"

  # --- 4. boot ---------------------------------------------------------------------------------
  # Guest budget: boot ~6 s plus each test's own bound (see guest/tests/*.sh), with margin.
  if [ -z "$TIMEOUT" ]; then
    TIMEOUT=30
    for t in $GUEST_TESTS; do TIMEOUT=$(( TIMEOUT + $(sh "$HERE/guest/tests/$t.sh" --budget) + 10 )); done
  fi
  # The host's references for the lockstep parts: the same scenario and length in-process,
  # `demo --fast`, whose can.log the guest's must equal byte for byte (check.py).
  for t in $GUEST_TESTS; do
    case "$t" in bench|fault)
      scen="$(sh "$HERE/guest/tests/$t.sh" --scenario)"; dur="$(sh "$HERE/guest/tests/$t.sh" --duration)"
      stamp "host reference for $t: wipcar-gateway demo --fast --scenario $scen --duration $dur"
      "${BIN[wipcar-gateway]}" demo --fast --scenario "$scen" --duration "$dur" --out "$OUT/host/$t" \
        --mavlink udpout:127.0.0.1:9 --log-level error >"$OUT/host-$t.txt" 2>&1 \
        || { echo "vcan-vm: the host reference run for $t failed:" >&2; tail -n 5 "$OUT/host-$t.txt" >&2; } ;;
    esac
  done
  # The build and the initramfs leave hundreds of MiB of dirty pages; their writeback
  # during the real-time parts would compete with QEMU for the host's I/O and CPU. Flush first.
  stamp "sync (write back the build's files before the real-time parts)"
  sync
  stamp "booting the guest (qemu-system-x86_64 -accel tcg, timeout ${TIMEOUT}s)"
  boot_start=$(date +%s)
  set +e
  ACCEL="-accel tcg,thread=multi"   # multi-threaded TCG: one host thread per vCPU
  # The guest runs real-time tests on an emulated CPU: as root, give QEMU a higher CPU priority
  # than the host's other work (builds), so a busy host does not starve it (WIPCAR_VCAN_NICE=0:
  # leave it as is). CI runs the stage alone, where this changes nothing.
  NICE=""
  if [ "$(id -u)" -eq 0 ] && [ "${WIPCAR_VCAN_NICE:--10}" != 0 ]; then NICE="nice -n ${WIPCAR_VCAN_NICE:--10}"; fi
  # WIPCAR_VCAN_SMP: the guest's vCPUs (default 2).
  # -cpu max: QEMU 7.2's TCG emulates AVX2 and FMA, so glibc's libm picks the same variants of
  # sin/cos/exp in the guest as on a host that has them. With the default qemu64 CPU it takes
  # the SSE2 variants, whose results differ in the last bit now and then: the simulated vehicle
  # then parts from the host's by one sensor LSB after some seconds (seen at 7.28 s of the
  # paper scenario), and the lockstep parts' can.log could not equal the host's.
  $NICE timeout --kill-after=10 "$TIMEOUT" qemu-system-x86_64 $ACCEL -cpu "${WIPCAR_VCAN_CPU:-max}" -smp "${WIPCAR_VCAN_SMP:-2}" -m 1024 \
    -nographic -no-reboot -nodefaults \
    -kernel "$KDIR/vmlinuz" -initrd "$STAGE/initramfs.cpio" \
    -append "console=ttyS0 quiet loglevel=3 panic=-1 rdinit=/init mitigations=off clocksource=tsc tsc=reliable" \
    -serial stdio -serial "file:$STAGE/results.bin" \
    </dev/null >"$OUT/console.log" 2>"$OUT/qemu.stderr"
  qemu_rc=$?
  set -e
  tr -d '\r' <"$OUT/console.log" >"$OUT/console.txt"
  # The lockstep parts' can.log equals the host's only if both take the same libm variants
  # (see the -cpu comment above): say so when the CPU features differ.
  host_flags="$(grep -m1 -o -w -E 'fma|avx2' /proc/cpuinfo | tr '\n' ' ')"
  guest_flags="$(sed -n 's/^WIPCAR-VM-CPUFLAGS //p' "$OUT/console.txt" | tail -n1)"
  if [ "$host_flags" != "$guest_flags" ]; then
    echo "vcan-vm: warning: host CPU flags [$host_flags] differ from the guest's [$guest_flags]: libm may differ in the last bit, and the lockstep can.log with it" >&2
  fi
  stamp "guest finished in $(( $(date +%s) - boot_start ))s (qemu exit status $qemu_rc)"
  [ "$qemu_rc" = 124 ] && echo "vcan-vm: the guest run hit the ${TIMEOUT}s timeout" >&2

  # Results shipped out over ttyS1: a gzipped tar whose md5 the guest printed on the console.
  want_md5="$(sed -n 's/^WIPCAR-RESULTS md5=\([0-9a-f]*\).*/\1/p' "$OUT/console.txt" | tail -n1)"
  if [ -s "$STAGE/results.bin" ] && [ -n "$want_md5" ] \
     && [ "$(md5sum <"$STAGE/results.bin" | cut -d' ' -f1)" = "$want_md5" ]; then
    mkdir -p "$OUT/guest"
    tar -xz -C "$OUT/guest" -f "$STAGE/results.bin"
  else
    echo "vcan-vm: no intact result files from the guest (md5 ${want_md5:-not printed})" >&2
  fi

  # --- 5. verdicts -----------------------------------------------------------------------------
  for t in $GUEST_TESTS; do
    rc="$(sed -n "s/^WIPCAR-TEST-END $t rc=\([0-9]*\)$/\1/p" "$OUT/console.txt" | tail -n1)"
    if [ -z "$rc" ]; then
      if grep -q "^WIPCAR-TEST-BEGIN $t$" "$OUT/console.txt"; then
        STATUS[$t]="FAILED: started in the guest but never finished (timeout or crash)"
      else
        STATUS[$t]="FAILED: never started in the guest"
      fi
    elif [ "$rc" != 0 ]; then
      STATUS[$t]="FAILED: exit status $rc in the guest"
    else
      STATUS[$t]="passed in the guest"
    fi
  done
  # Host-side checks of the result files (bounds, cantools, latency ratio).
  checks=""
  for t in $GUEST_TESTS; do case "$t" in bench|fault|wallbench|latency) checks="$checks $t" ;; esac; done
  if [ -n "$checks" ]; then
    stamp "host checks:$checks"
    # shellcheck disable=SC2086
    "$PY" "$HERE/check.py" --root "$ROOT" --results "$OUT/guest" --host "$OUT/host" --report "$OUT/host-checks.txt" $checks \
      || true
    for t in $checks; do
      verdict="$(sed -n "s/^CHECK $t \(.*\)$/\1/p" "$OUT/host-checks.txt" 2>/dev/null | tail -n1)"
      case "${STATUS[$t]}" in
        passed*)
          case "$verdict" in
            ok*) STATUS[$t]="passed (guest + host checks${verdict#ok})" ;;
            "") STATUS[$t]="FAILED: host checks gave no verdict (see $OUT/host-checks.txt)" ;;
            *) STATUS[$t]="FAILED host checks: $verdict" ;;
          esac ;;
      esac
    done
    cat "$OUT/host-checks.txt" 2>/dev/null || true
  fi
fi

# --- report ------------------------------------------------------------------------------------
failed=0
echo
echo "vcan-vm results (kernel $KPKG; files in $OUT):"
for t in $TESTS; do
  printf '  %-8s %s\n' "$t" "${STATUS[$t]}"
  case "${STATUS[$t]}" in passed*) ;; *) failed=1 ;; esac
done
if [ "$failed" = 1 ]; then
  if [ -f "$OUT/console.txt" ]; then
    echo "---- guest serial console ($OUT/console.txt) ----"
    cat "$OUT/console.txt"
    echo "---- end of guest console ----"
    [ -s "$OUT/qemu.stderr" ] && { echo "---- qemu stderr ----"; cat "$OUT/qemu.stderr"; }
  fi
  for t in "${!BUILDLOG[@]}"; do
    echo "---- build log of $t (${BUILDLOG[$t]}, last lines) ----"; tail -n 20 "${BUILDLOG[$t]}"
  done
elif [ "$VERBOSE" = 1 ] && [ -f "$OUT/console.txt" ]; then
  cat "$OUT/console.txt"
fi
passed=0; nfailed=0
for t in $TESTS; do case "${STATUS[$t]}" in passed*) passed=$((passed + 1)) ;; *) nfailed=$((nfailed + 1)) ;; esac; done
stamp "done"
echo "vcan-vm: $passed passed, $nfailed failed"
exit "$failed"
