"""numba's njit with its on-disk cache where one can be written.

The compiled kernels take ~10 s to compile once (the refinement's, calib/refine_kernel.py and
calib/geometry/visibility.py, ~3 s; stage 2's, calib/geometry/point_kernels.py and beside range_image,
edge_cost_maps, deskew and farthest point sampling, ~7 s, on the workers at their first frame: a fresh
install's first run takes that much longer); numba caches them beside the module or in the user's cache
folder. Where neither is writable (a read-only install, no HOME), numba refuses to cache at decoration
time: compile in memory instead.

A cached kernel is recompiled when its own file changes, not when a compiled helper it calls from another
file does (numba's cache looks at the kernel's file only: numba/numba#9563). refine_kernel's culling calls
geometry.visibility's z-buffer helpers, and its kernels this file's intrinsics (prefetch, fma, libm_pow):
after editing those, delete calib/__pycache__/refine_kernel.*.nb[ic].
"""

from __future__ import annotations

from numba import njit


def compiled(fn):
    """``njit(cache=True, nogil=True)``, or the same without the disk cache where none can be written."""
    try:
        return njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return njit(cache=False, nogil=True)(fn)


def _prefetch_intrinsic():
    """``prefetch(array, index)``: ask the CPU to bring array[index]'s cache line in (LLVM's llvm.prefetch:
    a read, kept in every cache level). A hint only: it never faults and changes no value."""
    from llvmlite import ir
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic

    @intrinsic
    def prefetch(typingctx, array, index):
        def codegen(context, builder, signature, args):
            array_type = signature.args[0]
            view = context.make_array(array_type)(context, builder, args[0])
            ptr = cgutils.get_item_pointer(context, builder, array_type, view, [args[1]], wraparound=False,
                                           boundscheck=False)
            i32 = ir.IntType(32)
            byte_ptr = builder.bitcast(ptr, ir.IntType(8).as_pointer())
            fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [byte_ptr.type, i32, i32, i32]),
                                                "llvm.prefetch.p0i8")
            builder.call(fn, [byte_ptr, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
            return context.get_dummy_value()

        return types.void(array, index), codegen

    return prefetch


prefetch = _prefetch_intrinsic()


def _float_intrinsics():
    """``fma(x, y, z)`` and ``libm_pow(x, y)`` for compiled code that must give numpy's bits.

    fma: x * y + z rounded once (LLVM's llvm.fma.f64: the CPU's fused multiply-add where it has one, a
    correctly rounded library call where not; the same value either way). numpy's 3 x 3 matmul goes to
    OpenBLAS, whose kernels here sum each element as fma(a2, b2, fma(a1, b1, a0 * b0)).
    libm_pow: the C library's pow, as numpy's ``np.float64 ** 2`` calls it. LLVM would rewrite
    ``pow(x, 2.0)`` to ``x * x``, which differs from glibc's pow in the last bit about once in a thousand;
    the declaration's ``nobuiltin`` keeps the call.
    """
    from llvmlite import ir
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic

    f64 = ir.DoubleType()

    @intrinsic
    def fma(typingctx, x, y, z):
        def codegen(context, builder, signature, args):
            fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(f64, [f64] * 3), "llvm.fma.f64")
            return builder.call(fn, args)

        return types.float64(types.float64, types.float64, types.float64), codegen

    @intrinsic
    def libm_pow(typingctx, x, y):
        def codegen(context, builder, signature, args):
            fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(f64, [f64] * 2), "pow")
            fn.attributes.add("nobuiltin")
            return builder.call(fn, args)

        return types.float64(types.float64, types.float64), codegen

    return fma, libm_pow


fma, libm_pow = _float_intrinsics()


@compiled
def _identity(x):  # pragma: no cover (compiled)
    return x


def initialise() -> None:
    """numba's one-time set-up in this process: ~0.35-0.45 s (LLVM, its target machine, the first kernel's
    load from the cache), paid at the first compiled call. Called before forking workers (calib.frame_workers),
    so they inherit it instead of each paying it again (stage 2's workers call compiled kernels from their
    first frame on: calib/geometry/point_kernels.py)."""
    _identity(0)
