"""A minimal FMI 2.0 co-simulation importer over ctypes, for calling the C functions
in any order (including illegal ones) and reading every log message.

The logger is variadic in C; our FMUs always call it with the format "%s" and the
message as the one extra argument, which on x86-64 arrives as a sixth pointer argument.
"""

import ctypes as C
import pathlib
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


class Fmu:
    """One unzipped FMU: its library, description and a log of every message."""

    def __init__(self, fmu_file):
        self.dir = tempfile.TemporaryDirectory()
        with zipfile.ZipFile(fmu_file) as archive:
            archive.extractall(self.dir.name)
        root = pathlib.Path(self.dir.name)
        self.description = read_model_description(str(fmu_file))
        identifier = self.description.coSimulation.modelIdentifier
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
        self.dir.cleanup()
