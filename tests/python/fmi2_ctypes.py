"""A minimal FMI 2.0 co-simulation importer over ctypes, for calling the C functions
in any order (including illegal ones) and reading every log message.

The logger is variadic in C; our FMUs always call it with the format "%s" and the
message as the one extra argument, which on x86-64 arrives as a sixth pointer argument.

With the platform win64 (`FMI2_CTYPES_PLATFORM=win64`, a Wine prefix in the environment
and the shim's path in `FMI2_SHIM`), the calls go to the FMU's win64 DLL instead: the
same ctypes arguments are sent to tests/win64/fmi2_shim.c under Wine, which makes each
call there and sends back what the FMU wrote and logged (`Win64Library`).
"""

import ctypes as C
import os
import pathlib
import struct
import subprocess
import tempfile
import zipfile

from fmpy import read_model_description

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4

LOGGER = C.CFUNCTYPE(None, C.c_void_p, C.c_char_p, C.c_int, C.c_char_p, C.c_char_p, C.c_char_p)


class CallbackFunctions(C.Structure):
    _fields_ = [
        ("logger", LOGGER),
        ("allocateMemory", C.c_void_p),
        ("freeMemory", C.c_void_p),
        ("stepFinished", C.c_void_p),
        ("componentEnvironment", C.c_void_p),
    ]


SIGNATURES = {
    "fmi2Instantiate": (C.c_void_p, [C.c_char_p, C.c_int, C.c_char_p, C.c_char_p, C.POINTER(CallbackFunctions), C.c_int, C.c_int]),
    "fmi2FreeInstance": (None, [C.c_void_p]),
    "fmi2SetDebugLogging": (C.c_int, [C.c_void_p, C.c_int, C.c_size_t, C.POINTER(C.c_char_p)]),
    "fmi2SetupExperiment": (C.c_int, [C.c_void_p, C.c_int, C.c_double, C.c_double, C.c_int, C.c_double]),
    "fmi2EnterInitializationMode": (C.c_int, [C.c_void_p]),
    "fmi2ExitInitializationMode": (C.c_int, [C.c_void_p]),
    "fmi2Terminate": (C.c_int, [C.c_void_p]),
    "fmi2Reset": (C.c_int, [C.c_void_p]),
    "fmi2GetReal": (C.c_int, [C.c_void_p, C.POINTER(C.c_uint), C.c_size_t, C.POINTER(C.c_double)]),
    "fmi2SetReal": (C.c_int, [C.c_void_p, C.POINTER(C.c_uint), C.c_size_t, C.POINTER(C.c_double)]),
    "fmi2GetBoolean": (C.c_int, [C.c_void_p, C.POINTER(C.c_uint), C.c_size_t, C.POINTER(C.c_int)]),
    "fmi2SetBoolean": (C.c_int, [C.c_void_p, C.POINTER(C.c_uint), C.c_size_t, C.POINTER(C.c_int)]),
    "fmi2SetInteger": (C.c_int, [C.c_void_p, C.POINTER(C.c_uint), C.c_size_t, C.POINTER(C.c_int)]),
    "fmi2GetInteger": (C.c_int, [C.c_void_p, C.POINTER(C.c_uint), C.c_size_t, C.POINTER(C.c_int)]),
    "fmi2SetString": (C.c_int, [C.c_void_p, C.POINTER(C.c_uint), C.c_size_t, C.POINTER(C.c_char_p)]),
    "fmi2GetString": (C.c_int, [C.c_void_p, C.POINTER(C.c_uint), C.c_size_t, C.POINTER(C.c_char_p)]),
    "fmi2DoStep": (C.c_int, [C.c_void_p, C.c_double, C.c_double, C.c_int]),
    "fmi2GetStatus": (C.c_int, [C.c_void_p, C.c_int, C.POINTER(C.c_int)]),
    "fmi2GetRealStatus": (C.c_int, [C.c_void_p, C.c_int, C.POINTER(C.c_double)]),
    "fmi2GetBooleanStatus": (C.c_int, [C.c_void_p, C.c_int, C.POINTER(C.c_int)]),
    "fmi2GetFMUstate": (C.c_int, [C.c_void_p, C.POINTER(C.c_void_p)]),
    "fmi2SetFMUstate": (C.c_int, [C.c_void_p, C.c_void_p]),
    "fmi2FreeFMUstate": (C.c_int, [C.c_void_p, C.POINTER(C.c_void_p)]),
    "fmi2SerializedFMUstateSize": (C.c_int, [C.c_void_p, C.c_void_p, C.POINTER(C.c_size_t)]),
    "fmi2SerializeFMUstate": (C.c_int, [C.c_void_p, C.c_void_p, C.c_char_p, C.c_size_t]),
    "fmi2DeSerializeFMUstate": (C.c_int, [C.c_void_p, C.c_char_p, C.c_size_t, C.POINTER(C.c_void_p)]),
    "fmi2GetDirectionalDerivative": (C.c_int, [C.c_void_p, C.c_void_p, C.c_size_t, C.c_void_p, C.c_size_t, C.c_void_p, C.c_void_p]),
    "fmi2EnterEventMode": (C.c_int, [C.c_void_p]),
}


class Win64Library:
    """The functions of SIGNATURES in a win64 DLL, called through fmi2_shim.exe under Wine
    with the arguments a ctypes function of that signature takes: what a pointer points
    to is sent, and written back after the call."""

    def __init__(self, dll, log):
        self._log = log
        # Strings the DLL gave (fmi2GetString), kept alive while their pointers are held.
        self._kept = []
        self._shim = subprocess.Popen(["wine", os.environ["FMI2_SHIM"], str(dll)], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        for name, (restype, argtypes) in SIGNATURES.items():
            setattr(self, name, lambda *args, name=name, restype=restype, argtypes=argtypes: self._call(name, restype, argtypes, args))

    def close(self):
        self._shim.stdin.close()
        self._shim.wait(timeout=60)

    def _read(self, length):
        data = self._shim.stdout.read(length)
        if len(data) != length:
            raise RuntimeError(f"fmi2_shim.exe ended (exit status {self._shim.poll()})")
        return data

    def _call(self, name, restype, argtypes, args):
        request = [struct.pack("<I", len(name)), name.encode(), struct.pack("<I", len(args))]
        answers = []  # (kind, target) of each argument whose pointee comes back
        for argtype, arg in zip(argtypes, args):
            kind, payload, target = self._argument(argtype, arg)
            request += [bytes([kind]), payload]
            answers.append((kind, target))
        self._shim.stdin.write(b"".join(request))
        self._shim.stdin.flush()
        (count,) = struct.unpack("<I", self._read(4))
        for _ in range(count):
            status, length = struct.unpack("<iI", self._read(8))
            category = self._read(length)
            (length,) = struct.unpack("<I", self._read(4))
            self._log(None, b"", status, category, b"%s", self._read(length))
        (result,) = struct.unpack("<Q", self._read(8))
        for kind, target in answers:
            if kind == 3:
                (length,) = struct.unpack("<Q", self._read(8))
                data = self._read(length)
                if target is not None:
                    C.memmove(C.addressof(target), data, len(data))
            elif kind == 4:
                (count,) = struct.unpack("<I", self._read(4))
                for i in range(count):
                    (length,) = struct.unpack("<i", self._read(4))
                    text = None if length < 0 else self._read(length)
                    if target is not None and target[i] != text:
                        self._kept.append(text)
                        target[i] = text
        if restype is None:
            return None
        if restype is C.c_void_p:
            return result or None
        return struct.unpack("<i", struct.pack("<Q", result)[:4])[0]

    @staticmethod
    def _argument(argtype, arg):
        """(kind, payload, what the answer is written back into) of one argument, as
        fmi2_shim.c reads it."""
        if arg is None or (isinstance(arg, C.c_void_p) and arg.value is None):
            return 2, b"", None
        if argtype is C.c_double:
            return 1, struct.pack("<d", float(arg)), None
        if argtype in (C.c_int, C.c_uint, C.c_size_t):
            value = arg.value if hasattr(arg, "value") else int(arg)
            return 0, struct.pack("<Q", value & 0xFFFFFFFFFFFFFFFF), None
        if argtype is C.POINTER(CallbackFunctions):
            return 5, b"", None
        target = getattr(arg, "_obj", arg)
        if argtype is C.POINTER(C.c_char_p):
            strings = [target] if isinstance(target, C.c_char_p) else list(target)
            values = [s.value if isinstance(s, C.c_char_p) else s for s in strings]
            payload = struct.pack("<I", len(values)) + b"".join(
                struct.pack("<i", -1) if v is None else struct.pack("<i", len(v)) + v for v in values)
            return 4, payload, (_StringSlots(target) if isinstance(target, C.c_char_p) else target)
        if isinstance(arg, int):
            return 0, struct.pack("<Q", arg), None
        if isinstance(arg, C.c_void_p):
            return 0, struct.pack("<Q", arg.value), None
        if isinstance(arg, bytes):
            return 3, struct.pack("<Q", len(arg) + 1) + arg + b"\0", None
        data = C.string_at(C.addressof(target), C.sizeof(target))
        return 3, struct.pack("<Q", len(data)) + data, target


class _StringSlots:
    """One c_char_p as a list of one string, for writing fmi2GetString's answer back."""

    def __init__(self, pointer):
        self.pointer = pointer

    def __getitem__(self, _):
        return self.pointer.value

    def __setitem__(self, _, value):
        self.pointer.value = value


def windows_uri(path):
    """The file URI of a Linux path as a win64 DLL under Wine sees it (drive Z:)."""
    return pathlib.PureWindowsPath("Z:" + str(path).replace("/", "\\")).as_uri()


class Fmu:
    """One unzipped FMU: its library, description and a log of every message."""

    def __init__(self, fmu_file):
        self.dir = tempfile.TemporaryDirectory()
        with zipfile.ZipFile(fmu_file) as archive:
            archive.extractall(self.dir.name)
        root = pathlib.Path(self.dir.name)
        self.description = read_model_description(str(fmu_file))
        identifier = self.description.coSimulation.modelIdentifier
        self.platform = os.environ.get("FMI2_CTYPES_PLATFORM", "linux64")
        if self.platform == "win64":
            self.lib = Win64Library(root / "binaries" / "win64" / f"{identifier}.dll", self._log)
            self.resources = windows_uri(root / "resources")
        else:
            self.lib = C.CDLL(str(root / "binaries" / "linux64" / f"{identifier}.so"))
            for name, (restype, argtypes) in SIGNATURES.items():
                function = getattr(self.lib, name)
                function.restype, function.argtypes = restype, argtypes
            self.resources = (root / "resources").as_uri()
        self.vr = {v.name: v.valueReference for v in self.description.modelVariables}
        self.messages = []
        self._logger = LOGGER(self._log)
        self.callbacks = CallbackFunctions(self._logger, None, None, None, None)

    def _log(self, _env, _name, status, category, fmt, arg):
        text = arg if fmt == b"%s" else fmt
        self.messages.append((status, category.decode(), (text or b"").decode()))

    def uri(self, path):
        """The file URI of a folder on this machine, as this FMU's library reads it."""
        return windows_uri(path) if self.platform == "win64" else pathlib.Path(path).as_uri()

    def log_text(self):
        return "\n".join(message for _, _, message in self.messages)

    def instantiate(self, guid=None, resources=None, kind=1, logging=False):
        guid = (guid or self.description.guid).encode()
        resources = (resources or self.resources).encode()
        return self.lib.fmi2Instantiate(b"test", kind, guid, resources, C.byref(self.callbacks), 0, int(logging))

    def initialised(self, start=0.0, stop=None, reals=None, booleans=None):
        """An instance set up and initialised with the given parameters and inputs."""
        c = self.instantiate()
        assert c, self.log_text()
        assert self.lib.fmi2SetupExperiment(c, 0, 0.0, start, int(stop is not None), stop or 0.0) == OK
        assert self.lib.fmi2EnterInitializationMode(c) == OK
        for name, value in (reals or {}).items():
            assert self.set_real(c, name, value) == OK, self.log_text()
        for name, value in (booleans or {}).items():
            assert self.set_boolean(c, name, value) == OK, self.log_text()
        assert self.lib.fmi2ExitInitializationMode(c) == OK, self.log_text()
        return c

    def set_real(self, c, name, value):
        vr = C.c_uint(self.vr[name] if isinstance(name, str) else name)
        return self.lib.fmi2SetReal(c, C.byref(vr), 1, C.byref(C.c_double(value)))

    def set_boolean(self, c, name, value):
        return self.lib.fmi2SetBoolean(c, C.byref(C.c_uint(self.vr[name])), 1, C.byref(C.c_int(int(value))))

    def set_integer(self, c, name, value):
        return self.lib.fmi2SetInteger(c, C.byref(C.c_uint(self.vr[name])), 1, C.byref(C.c_int(value)))

    def get_real(self, c, name):
        value = C.c_double()
        status = self.lib.fmi2GetReal(c, C.byref(C.c_uint(self.vr[name])), 1, C.byref(value))
        return status, value.value

    def close(self):
        if self.platform == "win64":
            self.lib.close()
        self.dir.cleanup()
