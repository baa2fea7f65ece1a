/* A remote end for tests/python/fmi2_ctypes.py: under Wine, this program loads one FMU's
 * win64 DLL and makes the FMI 2.0 calls the Python side sends on standard input, so that
 * the C-ABI probes written with ctypes for the linux64 library call the win64 binary the
 * same way. Built by the test with mingw-w64: x86_64-w64-mingw32-gcc -O2.
 *
 * Usage: fmi2_shim.exe LIBRARY.dll. Each request, little-endian:
 *   u32 length, the function's name; u32 argument count; per argument a kind byte and:
 *   0 integer or pointer: u64 | 1 double: f64 | 2 NULL | 3 buffer: u64 length, bytes
 *   (passed as a pointer to a copy, sent back after the call) | 4 strings: u32 count, per
 *   string i32 length (-1: NULL) and bytes (passed as an array of char *, sent back after
 *   the call) | 5 the callbacks (this program's logger).
 * Each answer: u32 message count, per message i32 status, u32 length and the category,
 * u32 length and the text; u64 the result (the status, or the pointer Instantiate gave);
 * then per buffer argument u64 length and bytes, per strings argument u32 count and per
 * string i32 length (-1: NULL) and bytes.
 *
 * Every function of FMI 2.0 co-simulation takes integers and pointers only, which the x64
 * Windows convention passes alike, but fmi2SetupExperiment and fmi2DoStep, whose doubles
 * go in the XMM registers: those two are called by their own types. */
#include <fcntl.h>
#include <io.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#define WIN32_LEAN_AND_MEAN
#include <windows.h>

typedef struct {
    void (*logger)(void *, const char *, int, const char *, const char *, ...);
    void *allocate_memory, *free_memory, *step_finished, *environment;
} Callbacks;

typedef uint64_t (*Plain)(uint64_t, uint64_t, uint64_t, uint64_t, uint64_t, uint64_t, uint64_t);
typedef int (*SetupExperiment)(void *, int, double, double, int, double);
typedef int (*DoStep)(void *, double, double, int);

/* The messages logged since the last answer, from any thread of the FMU's. */
static CRITICAL_SECTION lock;
static char *messages;
static size_t messages_length, message_count;

static void append(const void *bytes, size_t length) {
    messages = realloc(messages, messages_length + length);
    memcpy(messages + messages_length, bytes, length);
    messages_length += length;
}

static void logger(void *environment, const char *instance, int status, const char *category, const char *format, ...) {
    char text[65536];
    va_list arguments;
    va_start(arguments, format);
    vsnprintf(text, sizeof text, format, arguments);
    va_end(arguments);
    uint32_t category_length = category ? (uint32_t)strlen(category) : 0, text_length = (uint32_t)strlen(text);
    (void)environment, (void)instance;
    EnterCriticalSection(&lock);
    append(&status, 4);
    append(&category_length, 4);
    append(category ? category : "", category_length);
    append(&text_length, 4);
    append(text, text_length);
    message_count++;
    LeaveCriticalSection(&lock);
}

static Callbacks callbacks = {logger, NULL, NULL, NULL, NULL};

static int receive(void *into, size_t length) { return fread(into, 1, length, stdin) == length; }
static void reply(const void *bytes, size_t length) { fwrite(bytes, 1, length, stdout); }

enum { INTEGER, REAL, NONE, BUFFER, STRINGS, CALLBACKS };

typedef struct {
    uint8_t kind;
    uint64_t value;
    double real;
    uint64_t length; /* of a buffer, or the count of strings */
    char *bytes;
    char **strings;
} Argument;

static void *pointer(Argument *a) {
    switch (a->kind) {
    case INTEGER: return (void *)(uintptr_t)a->value;
    case BUFFER: return a->bytes;
    case STRINGS: return a->strings;
    case CALLBACKS: return &callbacks;
    default: return NULL;
    }
}

static int receive_argument(Argument *a) {
    memset(a, 0, sizeof *a);
    if (!receive(&a->kind, 1)) return 0;
    switch (a->kind) {
    case INTEGER: return receive(&a->value, 8);
    case REAL: return receive(&a->real, 8);
    case BUFFER:
        if (!receive(&a->length, 8)) return 0;
        a->bytes = malloc(a->length + 1);
        return receive(a->bytes, a->length);
    case STRINGS: {
        uint32_t count;
        if (!receive(&count, 4)) return 0;
        a->length = count;
        a->strings = calloc(count + 1, sizeof(char *));
        for (uint32_t i = 0; i < count; i++) {
            int32_t length;
            if (!receive(&length, 4)) return 0;
            if (length < 0) continue;
            a->strings[i] = malloc((size_t)length + 1);
            if (!receive(a->strings[i], (size_t)length)) return 0;
            a->strings[i][length] = 0;
        }
        return 1;
    }
    default: return 1;
    }
}

static void send_argument(Argument *a) {
    if (a->kind == BUFFER) {
        reply(&a->length, 8);
        reply(a->bytes, a->length);
    } else if (a->kind == STRINGS) {
        uint32_t count = (uint32_t)a->length;
        reply(&count, 4);
        for (uint32_t i = 0; i < count; i++) {
            int32_t length = a->strings[i] ? (int32_t)strlen(a->strings[i]) : -1;
            reply(&length, 4);
            if (length > 0) reply(a->strings[i], (size_t)length);
        }
    }
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: fmi2_shim.exe LIBRARY.dll\n");
        return 2;
    }
    _setmode(_fileno(stdin), _O_BINARY);
    _setmode(_fileno(stdout), _O_BINARY);
    InitializeCriticalSection(&lock);
    HMODULE library = LoadLibraryA(argv[1]);
    if (!library) {
        fprintf(stderr, "fmi2_shim: cannot load %s (Windows error %lu)\n", argv[1], GetLastError());
        return 1;
    }
    for (;;) {
        uint32_t name_length, count;
        char name[256];
        Argument arguments[8];
        if (!receive(&name_length, 4) || name_length >= sizeof name || !receive(name, name_length)) return 0;
        name[name_length] = 0;
        if (!receive(&count, 4) || count > 8) return 1;
        for (uint32_t i = 0; i < count; i++)
            if (!receive_argument(&arguments[i])) return 1;
        FARPROC function = GetProcAddress(library, name);
        if (!function) {
            fprintf(stderr, "fmi2_shim: %s has no %s\n", argv[1], name);
            return 1;
        }
        uint64_t result;
        Argument *a = arguments;
        if (strcmp(name, "fmi2SetupExperiment") == 0)
            result = (uint64_t)(int64_t)((SetupExperiment)(void *)function)(pointer(&a[0]), (int)a[1].value, a[2].real, a[3].real, (int)a[4].value, a[5].real);
        else if (strcmp(name, "fmi2DoStep") == 0)
            result = (uint64_t)(int64_t)((DoStep)(void *)function)(pointer(&a[0]), a[1].real, a[2].real, (int)a[3].value);
        else {
            uint64_t plain[7] = {0};
            for (uint32_t i = 0; i < count && i < 7; i++) plain[i] = (uint64_t)(uintptr_t)pointer(&a[i]);
            result = ((Plain)(void *)function)(plain[0], plain[1], plain[2], plain[3], plain[4], plain[5], plain[6]);
        }
        EnterCriticalSection(&lock);
        uint32_t logged = (uint32_t)message_count;
        reply(&logged, 4);
        reply(messages, messages_length);
        messages_length = message_count = 0;
        LeaveCriticalSection(&lock);
        reply(&result, 8);
        for (uint32_t i = 0; i < count; i++) send_argument(&arguments[i]);
        fflush(stdout);
        /* What the FMU was given stays allocated: a string set or a buffer handed over may
         * be kept by it (the test's process is short-lived). */
    }
}
