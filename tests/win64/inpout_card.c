/* A stand-in for inpoutx64.dll, for the tests of HwBridge's port backend on Windows (under
 * Wine): the three functions the backend loads, over a minimal PCL-818HG at base 0x300.
 * A conversion is always done at once (INT set); the A/D low register names the channel
 * last written to MUX; channel 0 (the sensor) reads code 410 (1.0 V in the 0 to 10 V
 * range), channel 1 (the fan) code 1638 (4.0 V). Every Out32 is appended to the file that
 * INPOUT_CARD_LOG names, as "port value" in hex and the writing process's id in decimal,
 * so that a test can read back the D/A writes and tell the FMU's from its guardian's.
 * Built by the test with mingw-w64: x86_64-w64-mingw32-gcc -shared. */
#include <stdio.h>
#include <stdlib.h>
#include <windows.h>

#define BASE 0x300

static int channel;

static int code_of(int ch) { return ch == 0 ? 410 : ch == 1 ? 1638 : 0; }

__declspec(dllexport) int IsInpOutDriverOpen(void) { return 1; }

__declspec(dllexport) void Out32(short port, short data) {
    int offset = (unsigned short)port - BASE;
    if (offset == 0x02) channel = data & 0x0F;
    const char *path = getenv("INPOUT_CARD_LOG");
    if (path) {
        FILE *log = fopen(path, "a");
        if (log) {
            fprintf(log, "%x %x %lu\n", (unsigned short)port, (unsigned char)data, GetCurrentProcessId());
            fclose(log);
        }
    }
}

__declspec(dllexport) short Inp32(short port) {
    int offset = (unsigned short)port - BASE;
    switch (offset) {
    case 0x00: return (short)(((code_of(channel) & 0x0F) << 4) | channel);
    case 0x01: return (short)(code_of(channel) >> 4);
    case 0x08: return 0x10 | 0x20; /* INT, single-ended; EOC not busy */
    default: return 0;
    }
}
