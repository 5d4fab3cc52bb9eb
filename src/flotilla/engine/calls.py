"""Calling a compiled function through its address, so that its code is not compiled again
inside its caller.

Numba links the whole module of every compiled callee into its caller's module and optimises
and generates code for the result again, so a function's code is compiled once for every
level of callers above it. The loop (:func:`flotilla.engine.loop.run_chunk`) sits above the
step (:func:`~flotilla.engine.step.advance`, :func:`~flotilla.engine.step.evaluate`), which
hold nearly all the engine's code: linked, the loop's module alone took a quarter of a cold
compile. :func:`call_at` calls such a function through an address handed in at run time
instead, so the caller's module holds only a declaration of it (the callee is still compiled,
once, in its own module and cache file).

The address comes from :func:`address_of` in the same process (it is not valid in another),
with a key computed from the argument types on both sides; a call with the address of an
overload for other types raises ``RuntimeError`` instead of jumping into the wrong code.
Results are those of a direct call: the callee is the same compiled function (LLVM inlines
neither, and the engine's arithmetic has no fast-math flag that inlining could change).
"""

from __future__ import annotations

import zlib

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


def signature_key(argtypes) -> int:
    """A key of the argument types (Numba types) that is the same in every process."""
    return zlib.crc32(repr(tuple(argtypes)).encode()) & 0x7FFFFFFF


def address_of(function, argtypes, returns_nothing: bool = False) -> tuple[int, int]:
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
    return address, signature_key(argtypes)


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
    expected = signature_key(argtypes)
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


__all__ = ["call_at", "call_void_at", "address_of", "return_type", "signature_key"]
