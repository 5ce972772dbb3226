#!/bin/sh
# Make sure clang with libFuzzer is available (for `make fuzz`), installing it from
# Debian's packages when missing. Needs root for apt-get; does nothing if clang works.
set -eu

have_libfuzzer() {
    command -v clang >/dev/null 2>&1 || return 1
    tmp=$(mktemp -d)
    printf '#include <stdint.h>\n#include <stddef.h>\nint LLVMFuzzerTestOneInput(const uint8_t *d, size_t n) { (void)d; (void)n; return 0; }\n' >"$tmp/probe.c"
    if clang -fsanitize=fuzzer "$tmp/probe.c" -o "$tmp/probe" >/dev/null 2>&1; then
        rm -rf "$tmp"
        return 0
    fi
    rm -rf "$tmp"
    return 1
}

if have_libfuzzer; then
    exit 0
fi
if [ "$(id -u)" != 0 ]; then
    echo "install_clang.sh: clang with libFuzzer is missing; run as root or: apt-get install clang" >&2
    exit 1
fi
echo "installing clang and libFuzzer from the Debian packages..." >&2
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq clang >/dev/null
if ! have_libfuzzer; then
    major=$(clang -dumpversion | cut -d. -f1)
    apt-get install -y -qq "libclang-rt-${major}-dev" >/dev/null
fi
have_libfuzzer || { echo "install_clang.sh: clang cannot build libFuzzer targets" >&2; exit 1; }
