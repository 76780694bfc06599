#!/usr/bin/env bash
# Build firmware/flowgraph_fw for the Arduino Uno with Debian's arduino-builder.
# Output: firmware/build/flowgraph_fw.ino.{hex,elf}. Idempotent; fails loudly.
# build.sh SKETCH.ino OUT_DIR builds another sketch (the tests' version 1 firmware) into OUT_DIR.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
sketch="${1:-$here/flowgraph_fw/flowgraph_fw.ino}"
out="${2:-$here/build}"
cache="$out/cache"
name="$(basename "$sketch")"

die() { echo "build.sh: $*" >&2; exit 1; }
command -v arduino-builder >/dev/null || die "arduino-builder not found (apt-get install arduino-builder arduino-core-avr)"
command -v avr-gcc >/dev/null || die "avr-gcc not found (apt-get install arduino-core-avr)"

# Debian's arduino-core-avr installs the AVR core under /usr/share/arduino/hardware and
# points compiler.path at the system gcc-avr in /usr/bin.
hardware=/usr/share/arduino/hardware
[ -f "$hardware/arduino/avr/boards.txt" ] || die "no AVR core in $hardware (apt-get install arduino-core-avr)"
# Debian's arduino-builder keeps its ctags settings in /usr/share/arduino-builder/platform.txt,
# read as a hardware root's platform.txt (the IDE's hardware/platform.txt).
builder=/usr/share/arduino-builder
[ -f "$builder/platform.txt" ] || die "no $builder/platform.txt (apt-get install arduino-builder)"

mkdir -p "$out" "$cache"
# gcc-avr 5.4's C++ headers lack DECIMAL_DIG; -Werror-free, but all warnings on.
arduino-builder -compile \
    -hardware "$builder" -hardware "$hardware" -tools "$builder" \
    -fqbn arduino:avr:uno \
    -build-path "$out" -build-cache "$cache" \
    -warnings all \
    -prefs=compiler.cpp.extra_flags=-DDECIMAL_DIG=__DECIMAL_DIG__ \
    "$sketch"

for f in "$name.hex" "$name.elf"; do
    [ -s "$out/$f" ] || die "expected $out/$f was not produced"
done
avr-size -C --mcu=atmega328p "$out/$name.elf" 2>/dev/null || avr-size "$out/$name.elf"
echo "build.sh: firmware at $out/$name.elf"
