"""Compensation for a use-after-free in pythonfmu 0.7.0's C++ runtime at process exit.

The root cause of the intermittent "corrupted double-linked list" abort at exit of every
process that ran this FMU (docs/fmu.md, "Exit-time abort"). pythonfmu's runtime library
(``binaries/linux64/TetherPlant.so``) keeps its Python-state guard in a global
``std::shared_ptr<PyState> pyState`` and *also* resets it in an
``__attribute__((destructor))`` function (``onLibraryUnload`` -> ``finalizePythonInterpreter``:
``pyState = nullptr``). At ``exit()`` (or ``dlclose``) the C++ static destructor of the
shared_ptr runs first (``__cxa_atexit``): the use count drops 1 -> 0 and the control block
(a 0x90-byte heap chunk) is freed, but the shared_ptr object keeps its pointers. Then the
library's destructor assigns ``nullptr`` to the destroyed object and so releases the freed
control block a second time: an atomic decrement of a word inside freed heap memory. When
that chunk sits in a malloc bin, the decremented word is the bin's back-link, and the next
``free`` next to it aborts (in our processes: the gfortran runtimes' finalisers, which run
later in ``_dl_fini``). Whether it aborts depends on the heap's history (hash seed, argv,
environment): observed from 0 to 60 % of runs.

:func:`pin_runtime_state` adds one reference to that control block, once per loaded copy of
the runtime library (fmpy loads one copy per extraction folder): the static destructor then
takes the count 2 -> 1 and the destructor function 1 -> 0, so the block is freed exactly once,
after its last use. The address of the (module-local) ``pyState`` is read from the library's
ELF symbol table and checked before anything is written: layout of a ``make_shared``
control block, use count exactly 1. If anything is not as expected nothing is changed.
"""
from __future__ import annotations

import ctypes
import os
import struct
import sys

_PYSTATE = b"_ZN12_GLOBAL__N_17pyStateE"  # (anonymous namespace)::pyState
_ANCHOR = b"finalizePythonInterpreter"  # exported: gives the library's load address
_DONE: dict[str, bool] = {}


def _symbols(path: str, names: tuple) -> dict:
    """st_value of the given symbols from the ELF64 ``.symtab`` of ``path``."""
    with open(path, "rb") as f:
        data = f.read()
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        return {}
    shoff, = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", data, shoff + i * shentsize) for i in range(shnum)]
    found = {}
    for sh in sections:
        if sh[1] != 2:  # SHT_SYMTAB
            continue
        strtab = sections[sh[6]]
        s_off = strtab[4]
        for k in range(sh[5] // 24):
            st_name, _info, _other, _shndx, st_value, _size = struct.unpack_from("<IBBHQQ", data, sh[4] + 24 * k)
            end = data.index(b"\0", s_off + st_name)
            name = data[s_off + st_name:end]
            if name in names:
                found[name] = st_value
    return found


def pin_runtime_state(resources: str | None) -> bool:
    """Add the missing reference to pythonfmu's ``pyState`` control block in the runtime
    library of the FMU extracted next to ``resources`` (once per library copy). Returns True
    if the reference is in place (now or from an earlier call), False if nothing was done."""
    if not resources or not sys.platform.startswith("linux"):
        return False
    so = os.path.realpath(os.path.join(resources, os.pardir, "binaries", "linux64", "TetherPlant.so"))
    if so in _DONE:
        return _DONE[so]
    ok = False
    try:
        syms = _symbols(so, (_PYSTATE, _ANCHOR))
        if len(syms) == 2:
            lib = ctypes.CDLL(so)  # already loaded by the host: the same copy
            anchor = ctypes.cast(lib.finalizePythonInterpreter, ctypes.c_void_p).value
            addr = anchor - syms[_ANCHOR] + syms[_PYSTATE]
            ptr, ctrl = struct.unpack("<QQ", ctypes.string_at(addr, 16))
            # std::_Sp_counted_ptr_inplace: vptr, use count (int), weak count (int), object
            if ctrl and ptr == ctrl + 16:
                use = ctypes.c_int.from_address(ctrl + 8)
                weak = ctypes.c_int.from_address(ctrl + 12)
                if use.value == 1 and weak.value == 1:
                    use.value = 2
                    ok = True
    except (OSError, ValueError, AttributeError, struct.error):
        ok = False
    _DONE[so] = ok
    return ok
