#!/bin/sh
# Rebuild this FMU's shared object from its sources (written by `bgc export-fmu`):
#
#     sh build.sh [OUTPUT.so]        (default: ../binaries/linux64/@MODEL_IDENTIFIER@.so)
#
# Needs gcc and the SUNDIALS 6 headers and static libraries (Debian: apt-get install libsundials-dev).
# SUNDIALS is linked statically and its symbols are kept hidden, so the shared object needs only
# libc and libm at run time.  SUNDIALS_LIB names the folder of the libsundials_*.a files.
set -eu
cd "$(dirname "$0")"
OUT=${1:-../binaries/linux64/@MODEL_IDENTIFIER@.so}
CC=${CC:-gcc}
SUNDIALS_LIB=${SUNDIALS_LIB:-/usr/lib/x86_64-linux-gnu}
STATIC=""
for lib in @SUNDIALS_LIBRARIES@; do
  if [ ! -f "$SUNDIALS_LIB/lib$lib.a" ]; then
    echo "build.sh: $SUNDIALS_LIB/lib$lib.a is missing (install libsundials-dev, or set SUNDIALS_LIB)" >&2
    exit 1
  fi
  STATIC="$STATIC $SUNDIALS_LIB/lib$lib.a"
done
mkdir -p "$(dirname "$OUT")"
# shellcheck disable=SC2086
$CC -shared -fPIC -fvisibility=hidden @CFLAGS@ -I. -o "$OUT" @SOURCES@ \
    -Wl,--exclude-libs,ALL -Wl,--no-undefined -Wl,--start-group $STATIC -Wl,--end-group -lm
