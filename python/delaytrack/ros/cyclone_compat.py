"""The calls the node makes that the Cyclone DDS 0.10 Python binding lacks.

The secure stack (``make install-secure``) is Debian's Cyclone DDS 0.10.2
and the binding 0.10.2 built against it; the project is written for the
binding 11. Of what the node and the sim-robot use (``cyclonedds.idl``
types, ``Qos``/``Policy``, ``DataReader.take``, ``DataWriter.write``,
``instance_handle``), two differ:

- ``cyclonedds._clayer.ddspy_take(reader, mask, n)`` (11) is
  ``ddspy_take(reader, n)`` in 0.10, which takes samples in any state: the
  mask the node passes (every sample, view and instance state).
- ``Entity.instance_handle`` fails in 0.10.2 (it calls ``int()`` on the
  ctypes value instead of reading its ``value``); it is read right here.
- ``DataReader.get_matched_publications()`` and
  ``get_matched_publication_data(handle)`` do not exist in 0.10. The first
  is made here with ``ctypes`` over libddsc's
  ``dds_get_matched_publications``; the second answers ``None`` (the node
  then names the writer without its participant).

And one more at exit: a process that ends with its participants still
open has Cyclone's receive threads running while the C library's exit
handlers run; with security on, one of them may then be decrypting a
message with an OpenSSL that has already been cleaned up, and the process
dies of SIGSEGV after its work is done (seen in 3 of 15 secured node runs
of 3 s). :func:`install` registers an exit handler that deletes every
Cyclone entity (``dds_delete(DDS_CYCLONEDDS_HANDLE)``, which stops those
threads) while the interpreter still runs.

:func:`install` mends all four, once, and only on a 0.10 binding.
"""

from __future__ import annotations

import atexit
import ctypes
from typing import Any

_installed = False
#: Cyclone's pseudo handle of the whole library (``dds/ddsc/dds_basic_types.h``:
#: ``DDS_MIN_PSEUDO_HANDLE + 256``); deleting it deletes every entity.
DDS_CYCLONEDDS_HANDLE = 0x7FFF0000 + 256


def is_010() -> bool:
    """Whether the loaded binding is 0.10's (its DataReader has no
    ``get_matched_publications``; 0.10 has no ``__version__`` to ask)."""
    from cyclonedds.sub import DataReader

    return not hasattr(DataReader, "get_matched_publications")


def install() -> bool:
    """Adapts a 0.10 binding to the 11 calls above; returns whether it did."""
    global _installed
    if _installed or not is_010():
        return False
    import cyclonedds._clayer as clayer
    from cyclonedds.__library__ import library_path
    from cyclonedds.core import DDSException, Entity
    from cyclonedds.internal import dds_c_t
    from cyclonedds.sub import DataReader

    take_010 = clayer.ddspy_take

    def ddspy_take(reader: int, *args: int) -> Any:
        # (reader, n) as 0.10 has it, or (reader, mask, n) as 11: 0.10 takes any state.
        return take_010(reader, args[-1])

    lib = ctypes.CDLL(str(library_path))
    matched = lib.dds_get_matched_publications
    matched.restype = ctypes.c_int32
    matched.argtypes = [ctypes.c_int32, ctypes.POINTER(ctypes.c_uint64), ctypes.c_size_t]

    def get_matched_publications(self: Any) -> list[int]:
        count = matched(self._ref, None, 0)
        if count < 0:
            raise DDSException(count, f"Occurred when getting the number of matched publications of {self!r}")
        if count == 0:
            return []
        handles = (ctypes.c_uint64 * count)()
        got = matched(self._ref, handles, count)
        if got < 0:
            raise DDSException(got, f"Occurred when getting the matched publications of {self!r}")
        return [int(h) for h in handles[: min(got, count)]]

    def get_matched_publication_data(self: Any, handle: int) -> None:
        return None

    def get_instance_handle(self: Any) -> int:
        handle = dds_c_t.instance_handle()
        ret = self._get_instance_handle(self._ref, ctypes.byref(handle))
        if ret != 0:
            raise DDSException(ret, f"Occurred when getting the instance handle for {self!r}")
        return int(handle.value)

    setattr(clayer, "ddspy_take", ddspy_take)  # noqa: B010 - replaced on the module the node imports it from
    setattr(DataReader, "get_matched_publications", get_matched_publications)  # noqa: B010
    setattr(DataReader, "get_matched_publication_data", get_matched_publication_data)  # noqa: B010
    setattr(Entity, "get_instance_handle", get_instance_handle)  # noqa: B010
    setattr(Entity, "instance_handle", property(get_instance_handle))  # noqa: B010
    delete = lib.dds_delete
    delete.restype = ctypes.c_int32
    delete.argtypes = [ctypes.c_int32]
    atexit.register(delete, DDS_CYCLONEDDS_HANDLE)
    _installed = True
    return True
