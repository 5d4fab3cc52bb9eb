"""Calling a compiled function through its address, so that its code is not compiled again
inside its caller.

Numba links the whole module of every compiled callee into its caller's module and optimises
and generates code for the result again, so a function's code is compiled once for every
level of callers above it. The loop (:func:`flotilla.engine.loop.run_chunk`) sits above the
step (:func:`~flotilla.engine.step.advance`, :func:`~flotilla.engine.step.evaluate`), which
hold nearly all the engine's code: linked, the loop's module alone took a quarter of a cold
compile. :func:`call_at` calls such a function through an address handed in at run time
instead, so the caller's module holds none of its code, not even its name (the callee is
still compiled, once, in its own module and cache file).

The address comes from :func:`address_of` in the same process (it is not valid in another),
with a key computed from the function's name, argument types and return type on both sides;
a call given the key of another overload (other types, or a callee compiled from other
sources than the caller expects) raises ``RuntimeError`` before the jump. The key cannot tell
an address from another process: the tuples that carry addresses
(:class:`flotilla.engine.loop.Kernels`, :class:`Address`) refuse to be pickled.
Results are those of a direct call: the callee is the same compiled function (LLVM inlines
neither, and the engine's arithmetic has no fast-math flag that inlining could change).
"""

from __future__ import annotations

import zlib
from typing import NamedTuple

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


def _describe(t) -> str:
    """A Numba type spelled out with the field names of its named tuples (a type's repr omits
    them: two fields of the same type swapped would read the same)."""
    if isinstance(t, types.BaseNamedTuple):
        return (f"{t.instance_class.__qualname__}("
                + ", ".join(f"{f}={_describe(u)}" for f, u in zip(t.fields, t.types)) + ")")
    if isinstance(t, (types.BaseTuple, tuple, list)):
        return "(" + ", ".join(_describe(u) for u in (t.types if isinstance(t, types.Type)
                                                      else t)) + ")"
    return repr(t)


def signature_key(name: str, argtypes, restype) -> int:
    """A key of a compiled function's name, argument types and return type (Numba types) that
    is the same in every process: a caller compiled against another version of the callee
    (Numba's cache recompiles a function only when its own file changes) finds another key."""
    text = name + _describe(tuple(argtypes)) + "->" + _describe(restype)
    return zlib.crc32(text.encode()) & 0x7FFFFFFF


class Address(NamedTuple):
    """(address, key) of a compiled function (:func:`address_of`); valid in this process only,
    so it refuses to be pickled."""

    address: int
    key: int

    def __reduce__(self):
        raise TypeError(NOT_PORTABLE)


#: Why a tuple of addresses cannot be pickled.
NOT_PORTABLE = ("compiled-function addresses are valid only in the process that looked them "
                "up: look them up again in the other process (flotilla.engine.loop.kernels_for)")


def address_of(function, argtypes, returns_nothing: bool = False) -> Address:
    """(address, key) of the compiled overload of ``function`` (a Numba dispatcher) for the
    Numba types ``argtypes``, compiling it or loading it from the cache first: what
    :func:`call_at` (or, with ``returns_nothing``, :func:`call_void_at`) needs to call it.
    Valid in this process only."""
    argtypes = tuple(types.unliteral(t) for t in argtypes)
    function.compile(argtypes)
    cres = function.overloads[argtypes]
    if returns_nothing and cres.signature.return_type != types.none:
        raise RuntimeError(f"{function.py_func.__qualname__} returns "
                           f"{cres.signature.return_type}, not None")
    address = cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name)
    if not address:
        raise RuntimeError(f"no compiled code of {function.py_func.__qualname__} for {argtypes}")
    return Address(address, signature_key(_name(function), argtypes, cres.signature.return_type))


def _name(function) -> str:
    return f"{function.py_func.__module__}.{function.py_func.__qualname__}"


def return_type(function, argtypes):
    """The Numba return type of ``function`` (a dispatcher) for ``argtypes``, compiling it or
    loading it from the cache first: for the argument types of a call further down."""
    argtypes = tuple(argtypes)
    function.compile(argtypes)
    return function.overloads[argtypes].signature.return_type


def _typing(function, address, key, args, restype):
    """(signature, codegen) of a call of ``function`` through ``address`` with ``args`` (a
    tuple type) returning ``restype``."""
    argtypes = tuple(types.unliteral(t) for t in args)
    expected = signature_key(_name(function.dispatcher), argtypes, restype)
    message = (f"flotilla: the address given for {function.dispatcher.py_func.__qualname__} is "
               f"not that of its overload for {argtypes}",)

    def codegen(context, builder, sig, llargs):
        _, addr, got, packed = llargs
        values = cgutils.unpack_tuple(builder, packed, len(argtypes))
        values = [context.cast(builder, v, t, u) for v, t, u in zip(values, args, argtypes)]
        same = builder.icmp_signed("==", got, context.get_constant(types.int64, expected))
        with cgutils.if_unlikely(builder, builder.not_(same)):
            context.call_conv.return_user_exc(builder, RuntimeError, message)
        fnty = context.call_conv.get_function_type(restype, argtypes)
        callee = builder.inttoptr(addr, fnty.as_pointer())
        status, res = context.call_conv.call_function(builder, callee, restype, argtypes,
                                                      values)
        with cgutils.if_unlikely(builder, status.is_error):
            context.call_conv.return_status_propagate(builder, status)
        return res

    return restype(function, types.int64, types.int64, args), codegen


def _is_call(function, args):
    return isinstance(function, types.Dispatcher) and isinstance(args, types.BaseTuple)


@intrinsic
def call_at(typingctx, function, address, key, args):
    """``function(*args)`` called through ``address`` (int64, from :func:`address_of` for the
    types of ``args``, a tuple), checked against ``key``. ``function`` is only typed here: it is
    compiled for those types (or loaded) but not linked into the caller."""
    if not _is_call(function, args):
        return None
    argtypes = tuple(types.unliteral(t) for t in args)
    return _typing(function, address, key, args, return_type(function.dispatcher, argtypes))


@intrinsic
def call_void_at(typingctx, function, address, key, args):
    """:func:`call_at` for a ``function`` that returns nothing (None), which is not even
    compiled while the caller is: the caller can be compiled while the callee is compiled in
    another process (:mod:`flotilla.engine.warmup`). Whoever looks up the address checks that
    the callee returns nothing (:func:`address_of` with ``returns_nothing``)."""
    if not _is_call(function, args):
        return None
    return _typing(function, address, key, args, types.none)


__all__ = ["call_at", "call_void_at", "address_of", "Address", "NOT_PORTABLE", "return_type",
           "signature_key"]
