#!/bin/sh
# Build checks for the reference firmware (no board needed):
#   ./build.sh host   host build of the protocol core with simulated regulators -> build/sim_board,
#                     and build/line_check (the core on a given clock: the conformance table's C side)
#   ./build.sh avr    the full sketch for an Arduino Uno with avr-gcc and Debian's arduino-core-avr
#                     (apt-get install gcc-avr avr-libc arduino-core-avr) -> build/mjsoft_regulator.hex
# Flashing is left to the Arduino IDE / arduino-cli / avrdude: open mjsoft_regulator/ as a sketch.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
out=${OUT_DIR:-$here/build}
mkdir -p "$out"
case "${1:-host}" in
host)
    ${CC:-cc} -std=c99 -O2 -Wall -Wextra -Werror -o "$out/sim_board" \
        "$here/host_check/sim_board.c" "$here/mjsoft_regulator/mjsoft_protocol.c" -lm
    ${CC:-cc} -std=c99 -O2 -Wall -Wextra -Werror -o "$out/line_check" \
        "$here/host_check/line_check.c" "$here/mjsoft_regulator/mjsoft_protocol.c"
    echo "$out/sim_board"
    ;;
avr)
    core=${ARDUINO_AVR:-/usr/share/arduino/hardware/arduino/avr}
    flags="-mmcu=atmega328p -DF_CPU=16000000L -DARDUINO=10819 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR -Os \
        -ffunction-sections -fdata-sections -I$core/cores/arduino -I$core/variants/standard \
        -I$here/mjsoft_regulator -DDECIMAL_DIG=17"  # DECIMAL_DIG: Debian's core vs avr-gcc 5.4
    objs=""
    for src in "$core"/cores/arduino/*.c "$here/mjsoft_regulator/mjsoft_protocol.c"; do
        o="$out/$(basename "$src").o"; avr-gcc $flags -std=gnu11 -c "$src" -o "$o"; objs="$objs $o"
    done
    for src in "$core"/cores/arduino/*.cpp; do
        o="$out/$(basename "$src").o"
        avr-g++ $flags -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -c "$src" -o "$o"
        objs="$objs $o"
    done
    # What the Arduino builder does with a sketch: prepend Arduino.h, compile as C++.
    { echo '#include <Arduino.h>'; cat "$here/mjsoft_regulator/mjsoft_regulator.ino"; } > "$out/sketch.cpp"
    avr-g++ $flags -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -Wall -Wextra -Werror \
        -c "$out/sketch.cpp" -o "$out/sketch.o"
    avr-gcc -mmcu=atmega328p -Os -Wl,--gc-sections -o "$out/mjsoft_regulator.elf" "$out/sketch.o" $objs -lm
    avr-objcopy -O ihex -R .eeprom "$out/mjsoft_regulator.elf" "$out/mjsoft_regulator.hex"
    avr-size -C --mcu=atmega328p "$out/mjsoft_regulator.elf" 2>/dev/null || avr-size "$out/mjsoft_regulator.elf"
    ;;
*)
    echo "usage: $0 host|avr" >&2; exit 2 ;;
esac
