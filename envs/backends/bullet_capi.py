"""PyBullet's C API, for compiled loops: a client's handle, the functions' addresses, the calls.

pybullet's Python functions are thin wrappers of its physics client's C API (the ``b3*`` functions
of ``PhysicsClientC_API.h``, exported by the pybullet extension module itself). A compiled loop
that calls the same C functions in the same order gets the same numbers without the wrappers'
argument parsing and result tuples: the kuka backend's physics step, ~20 us in calls of 10 with
pybullet's Python functions, takes ~13 us (measured, ``hri-games perf --only kuka_backend``).

Two things are not in the C API's exports:

- **The client handle** of a connection that pybullet made (a ``physicsClientId``) is an entry of
  the module's static array ``sPhysicsClients1``. Its address is read from the extension's ELF
  symbol table (pybullet's wheels keep it) and checked against the connection before use
  (:meth:`CApi.handle`). Where it cannot be found (another platform, a stripped build),
  :func:`c_api` is None and the callers keep their Python loop.
- **Calls through an address** from numba: :func:`call_pointer`, :func:`call_int` and
  :func:`call_void` take a function's address (:meth:`CApi.address`) and a tuple of arguments
  whose numba types are the C parameters' (``np.int32`` for ``int``, ``float`` for ``double``,
  ``int`` (int64) for pointers and handles). The addresses are runtime arguments, not
  constants, so the compiled loops stay in numba's cache.

The loops are checked bit for bit against the Python calls they replace (tests).
"""

from __future__ import annotations

import ctypes
import sys
from functools import cache

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = ["CApi", "c_api", "call_int", "call_pointer", "call_void", "load_float64", "load_int32",
           "load_int64"]  # fmt: skip

# Values of PyBullet's C enums (SharedMemoryPublic.h): the statuses that the loops check, as
# pybullet's own wrappers check them (EnumSharedMemoryServerStatus), a control mode and a frame.
ACTUAL_STATE_COMPLETED, INVERSE_DYNAMICS_COMPLETED = 21, 33
JACOBIAN_COMPLETED, MASS_MATRIX_COMPLETED = 35, 37
CONTROL_MODE_TORQUE, EF_WORLD_FRAME = 1, 2

_SHT_SYMTAB, _SHT_DYNSYM = 2, 11
# x86-64 and AArch64: their C calling conventions pass a 32-bit int in the low half of a
# register, as the calls below do (others, e.g. ppc64le, want it sign-extended)
_MACHINES = (62, 183)
_STT_OBJECT = 1
_CLIENT_TABLE_BYTES = 8 * 1024  # sPhysicsClients1[MAX_PHYSICS_CLIENTS], pointers
_SECTION = np.dtype(
    [("name", "<u4"), ("type", "<u4"), ("flags", "<u8"), ("addr", "<u8"), ("offset", "<u8"),
     ("size", "<u8"), ("link", "<u4"), ("info", "<u4"), ("align", "<u8"), ("entsize", "<u8")]
)  # fmt: skip
_SYMBOL = np.dtype(
    [("name", "<u4"), ("info", "u1"), ("other", "u1"), ("shndx", "<u2"), ("value", "<u8"),
     ("size", "<u8")]
)  # fmt: skip
_ANCHOR = "b3CanSubmitCommand"  # an exported function: where the module was loaded


def _symbols(path: str, wanted: dict[str, int]) -> dict[str, tuple[int, int, int]] | None:
    """``{name: (value, size, info)}`` of the symbols ``wanted`` (name: the type of the section
    that lists it) in the ELF64 little-endian x86-64 or AArch64 shared object ``path``; None if
    it is not one or a symbol is missing."""
    with open(path, "rb") as file:
        header = _read(file, 0, 64)
        if header[:6] != b"\x7fELF\x02\x01":  # ELF, 64-bit, little-endian
            return None
        if int.from_bytes(header[0x12:0x14], "little") not in _MACHINES:
            return None
        offset = int.from_bytes(header[0x28:0x30], "little")
        count = int.from_bytes(header[0x3C:0x3E], "little")
        sections = np.frombuffer(_read(file, offset, count * _SECTION.itemsize), _SECTION)
        found = {}
        for name, kind in wanted.items():
            hits = np.flatnonzero(sections["type"] == kind)
            if not hits.size:
                return None
            table, strings = sections[hits[0]], sections[sections[hits[0]]["link"]]
            names = _read(file, int(strings["offset"]), int(strings["size"]))
            at = names.find(b"\0" + name.encode() + b"\0")  # the name starts at at + 1
            symbols = np.frombuffer(_read(file, int(table["offset"]), int(table["size"])), _SYMBOL)
            match = symbols[symbols["name"] == at + 1]
            if at < 0 or not match.size:
                return None
            found[name] = (int(match["value"][0]), int(match["size"][0]), int(match["info"][0]))
        return found


def _read(file, offset: int, size: int) -> bytes:
    file.seek(offset)
    return file.read(size)


class CApi:
    """The C API of the loaded pybullet module: function addresses and client handles."""

    def __init__(self, library: ctypes.CDLL, clients: int, size: int) -> None:
        self._library, self._clients, self._size = library, clients, size
        self._library.b3CanSubmitCommand.argtypes = [ctypes.c_void_p]
        self._library.b3GetNumJoints.argtypes = [ctypes.c_void_p, ctypes.c_int]

    def address(self, name: str) -> int:
        """The address of the exported C function ``name``."""
        return ctypes.cast(getattr(self._library, name), ctypes.c_void_p).value or 0

    def slot(self, client_id: int) -> int:
        """The address of the handle of pybullet's connection ``client_id`` (0 once it is
        closed: a compiled loop checks it before each run, :func:`load_int64`)."""
        if not 0 <= client_id < self._size // 8:
            raise ValueError(f"client_id must be a pybullet connection, got {client_id}")
        return self._clients + 8 * client_id

    def handle(self, client_id: int, body: int, num_joints: int) -> int:
        """The handle of pybullet's connection ``client_id``, checked: it can take a command and
        sees ``num_joints`` joints on ``body`` (what pybullet's ``getNumJoints`` reports)."""
        handle = ctypes.c_void_p.from_address(self.slot(client_id)).value or 0
        library = self._library
        if not (handle and library.b3CanSubmitCommand(handle)
                and library.b3GetNumJoints(handle, body) == num_joints):  # fmt: skip
            raise RuntimeError(f"pybullet connection {client_id} has no usable C API handle")
        return handle


@cache
def c_api() -> CApi | None:
    """The loaded pybullet module's :class:`CApi`, or None where its client table cannot be
    found (not an ELF64 little-endian build, or its symbol table stripped)."""
    import pybullet

    if not sys.platform.startswith("linux"):
        return None
    path = pybullet.__file__
    found = _symbols(path, {"sPhysicsClients1": _SHT_SYMTAB, _ANCHOR: _SHT_DYNSYM})
    if found is None:
        return None
    library = ctypes.CDLL(path)
    base = (ctypes.cast(getattr(library, _ANCHOR), ctypes.c_void_p).value or 0) - found[_ANCHOR][0]
    clients, size, info = found["sPhysicsClients1"]
    if info & 0xF != _STT_OBJECT or size != _CLIENT_TABLE_BYTES:  # not the table we know
        return None
    return CApi(library, base + clients, size)


def _caller(restype):
    """An intrinsic ``call(address, args)``: the C function at ``address`` (int64) on the tuple
    ``args``, its parameter types those of the tuple's items, returning ``restype``."""

    @intrinsic
    def call(typingctx, address, args):
        if not isinstance(address, types.Integer) or not isinstance(args, types.BaseTuple):
            return None

        def codegen(context, builder, signature, llargs):
            result = ir.VoidType() if restype == types.void else context.get_value_type(restype)
            params = [context.get_value_type(t) for t in args.types]
            function = builder.inttoptr(llargs[0], ir.FunctionType(result, params).as_pointer())
            values = [builder.extract_value(llargs[1], i) for i in range(len(params))]
            value = builder.call(function, values)
            return context.get_dummy_value() if restype == types.void else value

        return restype(address, args), codegen

    return call


call_pointer = _caller(types.int64)  # a handle or pointer result
call_int = _caller(types.int32)
call_void = _caller(types.void)


def _loader(value_type, numba_type):
    """An intrinsic ``load(address)``: the value of LLVM type ``value_type`` at ``address``, as
    ``numba_type`` (integers sign-extended to int64)."""

    @intrinsic
    def load(typingctx, address):
        if not isinstance(address, types.Integer):
            return None

        def codegen(context, builder, signature, llargs):
            value = builder.load(builder.inttoptr(llargs[0], value_type.as_pointer()))
            if isinstance(value_type, ir.IntType) and value_type.width < 64:
                return builder.sext(value, ir.IntType(64))
            return value

        return numba_type(address), codegen

    return load


load_int64 = _loader(ir.IntType(64), types.int64)  # a pointer, or a client table's slot
load_int32 = _loader(ir.IntType(32), types.int64)  # an ``int`` a C function wrote
load_float64 = _loader(ir.DoubleType(), types.float64)  # a ``double`` of a C API array
