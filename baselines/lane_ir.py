"""The two loops of the lane kernel as explicit LLVM vector code (numba intrinsics).

:func:`baselines.lanes.solve_cyclic_lanes` keeps :data:`LANES` rows side by side; its two
inner loops, a pass of cycles (:func:`lane_pass`) and the rebuild of positions
(:func:`lane_rebuild`), are written here as LLVM IR on ``<4 x double>`` vectors, one vector per
:data:`WIDTH` lanes, :data:`GROUPS` vectors interleaved so that one group's dependency chain
fills another's wait. Each lane does exactly the operations of
:func:`baselines.kernels.cyclic_kernel` in its order (IEEE add, multiply, divide, square root
and ``copysign`` give the same bits in a vector as in a scalar register; no fused
multiply-add is emitted), with ``select`` where the one-row kernel branches: an idle lane
computes a cycle and throws it away.

Why IR and not numba code that LLVM vectorises: the earlier straight-line version (every lane
written out, LLVM's SLP vectoriser switched on for it) kept the lanes' running state in
registers only partly, took the per-lane selects apart lane by lane, and compiled for about
13 s. Here the state lives in vector registers (``phi`` nodes) for the whole pass, and the
functions compile in well under a second.

Layout: every per-lane array is C-contiguous with the lanes last, ``(rows, LANES)`` float64,
element ``[r, l]`` at ``r * LANES + l``; the callers allocate them so (``lane_work``).
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["FIELDS", "GROUPS", "LANES", "WIDTH", "lane_pass", "lane_rebuild"]

WIDTH = 4
"""Doubles per vector (AVX2)."""
GROUPS = 2
"""Vectors of lanes interleaved per thread."""
LANES = WIDTH * GROUPS
"""Rows side by side per thread."""

# The fields of the pass state, rows of a (FIELDS, LANES) float64 array: end point, target,
# lowest joint of the lane's pass, running (1.0 / 0.0), the joint at which the lane reached the
# target (-1.0: not yet), the lowest joint moved (n: none), joint moves.
EX, EY, TX, TY, LOW, RUN, HIT, DIRTY, MOVES = range(9)
FIELDS = 9

_F64 = ir.DoubleType()
_I64 = ir.IntType(64)
_I32 = ir.IntType(32)
_I1 = ir.IntType(1)
_VEC = ir.VectorType(_F64, WIDTH)
_IVEC = ir.VectorType(_I64, WIDTH)
_MASK = ir.VectorType(_I1, WIDTH)


class _Vectors:
    """Vector operations on one IR builder (the few the two loops need)."""

    def __init__(self, builder: ir.IRBuilder) -> None:
        self.b = builder
        module = builder.module
        self._sqrt = cgutils.get_or_insert_function(
            module, ir.FunctionType(_VEC, [_VEC]), "llvm.sqrt.v4f64"
        )
        self._copysign = cgutils.get_or_insert_function(
            module, ir.FunctionType(_VEC, [_VEC, _VEC]), "llvm.copysign.v4f64"
        )

    def const(self, x: float) -> ir.Constant:
        return ir.Constant(_VEC, [x] * WIDTH)

    def splat(self, scalar: ir.Value) -> ir.Value:
        """A vector of ``WIDTH`` copies of ``scalar`` (a double, an i1 or an i64)."""
        vector_type = ir.VectorType(scalar.type, WIDTH)
        undef = ir.Constant(vector_type, ir.Undefined)
        one = self.b.insert_element(undef, scalar, ir.Constant(_I32, 0))
        return self.b.shuffle_vector(
            one, undef, ir.Constant(ir.VectorType(_I32, WIDTH), [0] * WIDTH)
        )

    def _pointer(self, data: ir.Value, offset: ir.Value, vector_type: ir.Type) -> ir.Value:
        element = self.b.gep(data, [offset], inbounds=True)
        return self.b.bitcast(element, vector_type.as_pointer())

    def load(self, data: ir.Value, offset: ir.Value, vector_type: ir.Type = _VEC) -> ir.Value:
        """The ``WIDTH`` elements of ``data`` from element ``offset`` (an i64)."""
        return self.b.load(self._pointer(data, offset, vector_type), align=8)

    def store(self, value: ir.Value, data: ir.Value, offset: ir.Value) -> None:
        self.b.store(value, self._pointer(data, offset, value.type), align=8)

    def add(self, a: ir.Value, b: ir.Value) -> ir.Value:
        return self.b.fadd(a, b)

    def sub(self, a: ir.Value, b: ir.Value) -> ir.Value:
        return self.b.fsub(a, b)

    def mul(self, a: ir.Value, b: ir.Value) -> ir.Value:
        return self.b.fmul(a, b)

    def div(self, a: ir.Value, b: ir.Value) -> ir.Value:
        return self.b.fdiv(a, b)

    def sqrt(self, a: ir.Value) -> ir.Value:
        return self.b.call(self._sqrt, [a])

    def copysign(self, magnitude: ir.Value, sign: ir.Value) -> ir.Value:
        return self.b.call(self._copysign, [magnitude, sign])

    def cmp(self, op: str, a: ir.Value, b: ir.Value) -> ir.Value:
        """Numba's float comparison (ordered, but ``!=`` unordered: true on a NaN) as a mask.

        A mask is all ones (true) or zeros per lane in an ``<4 x i64>``: combined with integer
        ``and``/``or``, it stays in a vector register; ``<4 x i1>`` vectors were packed to
        ``<4 x i32>`` and back between every two operations.
        """
        if op == "!=":
            flag = self.b.fcmp_unordered(op, a, b)
        else:
            flag = self.b.fcmp_ordered(op, a, b)
        return self.mask(flag)

    def mask(self, flag: ir.Value) -> ir.Value:
        """An ``i1`` vector (or scalar: splatted) as a mask."""
        if not isinstance(flag.type, ir.VectorType):
            flag = self.splat(flag)
        return self.b.sext(flag, _IVEC)

    def pick(self, flag: ir.Value, a: ir.Value, b: ir.Value) -> ir.Value:
        """``a if flag else b`` per lane (``flag`` a mask, an ``i1`` vector or an ``i1``)."""
        if flag.type == _IVEC:
            flag = self.b.icmp_signed("<", flag, ir.Constant(_IVEC, 0))
        return self.b.select(flag, a, b)

    def negate(self, mask: ir.Value) -> ir.Value:
        return self.b.xor(mask, ir.Constant(_IVEC, -1))

    def both(self, a: ir.Value, b: ir.Value) -> ir.Value:
        return self.b.and_(a, b)

    def either(self, a: ir.Value, b: ir.Value) -> ir.Value:
        return self.b.or_(a, b)


def _data(context, builder, array_type, value):  # type: ignore[no-untyped-def]
    return context.make_array(array_type)(context, builder, value).data


def _offset(builder: ir.IRBuilder, row: ir.Value, lane: int) -> ir.Value:
    return builder.add(row, ir.Constant(_I64, lane))


def _is_lane_array(t: types.Type, dtype: types.Type = types.float64) -> bool:
    return isinstance(t, types.Array) and t.layout == "C" and t.dtype == dtype


@intrinsic
def lane_pass(typingctx, px, py, zc, zs, state, cos_step, sin_step, cos_sq, limit_sq, clamp,
              positive, top, lowest):  # type: ignore[no-untyped-def]  # fmt: skip
    """One pass of every lane, joints ``top`` down to ``lowest`` (at least one), in place.

    ``px, py`` (shape ``(n + 1, LANES)``) are the joint positions, ``zc, zs`` (``(n, LANES)``)
    the joints, updated where a lane moves one; ``state`` (``(FIELDS, LANES)``) the lanes'
    pass state (the fields above), read at the start and written back at the end. The pass
    ends early once no lane runs. Each lane's cycle is
    :func:`baselines.kernels._cycle` followed by the one-row kernel's target test.
    """
    arrays = (px, py, zc, zs, state)
    if not all(_is_lane_array(a) for a in arrays):
        return None
    if not all(isinstance(a, types.Float) for a in (cos_step, sin_step, cos_sq, limit_sq)):
        return None
    if not all(isinstance(a, types.Boolean) for a in (clamp, positive)):
        return None
    if not all(isinstance(a, types.Integer) for a in (top, lowest)):
        return None
    signature = types.none(px, py, zc, zs, state, cos_step, sin_step, cos_sq, limit_sq, clamp,
                           positive, top, lowest)  # fmt: skip

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        b = builder
        v = _Vectors(b)
        t = sig.args
        bx_d, by_d, zc_d, zs_d, st_d = (_data(context, b, t[k], args[k]) for k in range(5))
        cs, ss, csq, lim = (
            v.splat(context.cast(b, args[k], t[k], types.float64)) for k in range(5, 9)
        )
        clamp_v = v.mask(args[9])
        positive_v = v.mask(args[10])
        negative_v = v.negate(positive_v)
        top_i = context.cast(b, args[11], t[11], types.int64)
        lowest_i = context.cast(b, args[12], t[12], types.int64)
        zero, one, lanes = v.const(0.0), v.const(1.0), ir.Constant(_I64, LANES)

        def field(f: int, g: int) -> ir.Value:
            return ir.Constant(_I64, f * LANES + g * WIDTH)

        # Per group: the running values (end point, running, hit joint, dirty, moves) and the
        # fixed ones (target, lowest joint of the pass).
        start = []
        fixed = []
        for g in range(GROUPS):
            run = v.cmp("!=", v.load(st_d, field(RUN, g)), zero)
            start.append(
                [v.load(st_d, field(EX, g)), v.load(st_d, field(EY, g)), run]
                + [v.load(st_d, field(f, g)) for f in (HIT, DIRTY, MOVES)]
            )
            fixed.append([v.load(st_d, field(f, g)) for f in (TX, TY, LOW)])
        entry = b.basic_block
        loop = b.append_basic_block("lane_pass.loop")
        done = b.append_basic_block("lane_pass.done")
        b.branch(loop)
        b.position_at_end(loop)
        i = b.phi(_I64)
        i.add_incoming(top_i, entry)
        phis = []
        for g in range(GROUPS):
            group = [b.phi(x.type) for x in start[g]]
            for phi, x in zip(group, start[g], strict=True):
                phi.add_incoming(x, entry)
            phis.append(group)
        fi = v.splat(b.sitofp(i, _F64))
        row = b.mul(i, lanes)
        ends = []
        any_running = None
        for g in range(GROUPS):
            ex, ey, run, hit_at, dirty, moves = phis[g]
            tx, ty, low = fixed[g]
            at = _offset(b, row, g * WIDTH)
            act = v.both(run, v.cmp(">=", fi, low))
            bx = v.load(bx_d, at)
            by = v.load(by_d, at)
            zci = v.load(zc_d, at)
            zsi = v.load(zs_d, at)
            ux = v.sub(ex, bx)
            uy = v.sub(ey, by)
            wx = v.sub(tx, bx)
            wy = v.sub(ty, by)
            uu = v.add(v.mul(ux, ux), v.mul(uy, uy))
            ww = v.add(v.mul(wx, wx), v.mul(wy, wy))
            prod = v.mul(uu, ww)
            d = v.add(v.mul(ux, wx), v.mul(uy, wy))
            c = v.sub(v.mul(ux, wy), v.mul(uy, wx))
            moved = v.both(
                v.both(act, v.cmp(">", prod, zero)),
                v.either(v.cmp("!=", c, zero), v.cmp("<", d, zero)),
            )
            dd = v.mul(d, d)
            cp = v.mul(csq, prod)
            negative_d = v.cmp("<", d, zero)
            clamped = v.both(
                clamp_v,
                v.either(
                    v.both(positive_v, v.either(negative_d, v.cmp("<", dd, cp))),
                    v.both(v.both(negative_v, negative_d), v.cmp(">", dd, cp)),
                ),
            )
            rs_clamp = v.copysign(ss, c)
            ex_clamp = v.sub(v.add(bx, v.mul(cs, ux)), v.mul(rs_clamp, uy))
            ey_clamp = v.add(v.add(by, v.mul(rs_clamp, ux)), v.mul(cs, uy))
            inv_w = v.div(one, v.sqrt(ww))
            norm_u = v.sqrt(uu)
            k = v.mul(norm_u, inv_w)
            ex_free = v.add(bx, v.mul(wx, k))
            ey_free = v.add(by, v.mul(wy, k))
            inv = v.div(inv_w, norm_u)
            rc = v.pick(clamped, cs, v.mul(d, inv))
            rs = v.pick(clamped, rs_clamp, v.mul(c, inv))
            ex = v.pick(moved, v.pick(clamped, ex_clamp, ex_free), ex)
            ey = v.pick(moved, v.pick(clamped, ey_clamp, ey_free), ey)
            zc_new = v.sub(v.mul(zci, rc), v.mul(zsi, rs))
            zs_new = v.add(v.mul(zci, rs), v.mul(zsi, rc))
            dx = v.sub(ex, tx)
            dy = v.sub(ey, ty)
            hit = v.both(act, v.cmp("<", v.add(v.mul(dx, dx), v.mul(dy, dy)), lim))
            run = v.both(run, v.negate(hit))
            v.store(v.pick(moved, zc_new, zci), zc_d, at)
            v.store(v.pick(moved, zs_new, zsi), zs_d, at)
            ends.append(
                [ex, ey, run, v.pick(hit, fi, hit_at), v.pick(moved, fi, dirty),
                 v.add(moves, v.pick(moved, one, zero))]
            )  # fmt: skip
            any_running = run if any_running is None else v.either(any_running, run)
        signs = b.icmp_signed("<", any_running, ir.Constant(_IVEC, 0))
        running = b.icmp_unsigned(
            "!=", b.bitcast(signs, ir.IntType(WIDTH)), ir.Constant(ir.IntType(WIDTH), 0)
        )
        i_next = b.sub(i, ir.Constant(_I64, 1))
        more = b.and_(running, b.icmp_signed(">=", i_next, lowest_i))
        body = b.basic_block
        i.add_incoming(i_next, body)
        for g in range(GROUPS):
            for phi, x in zip(phis[g], ends[g], strict=True):
                phi.add_incoming(x, body)
        b.cbranch(more, loop, done)
        b.position_at_end(done)
        for g in range(GROUPS):
            ex, ey, run, hit_at, dirty, moves = ends[g]
            v.store(ex, st_d, field(EX, g))
            v.store(ey, st_d, field(EY, g))
            v.store(v.pick(run, one, zero), st_d, field(RUN, g))
            v.store(hit_at, st_d, field(HIT, g))
            v.store(dirty, st_d, field(DIRTY, g))
            v.store(moves, st_d, field(MOVES, g))
        return context.get_dummy_value()

    return signature, codegen


@intrinsic
def lane_rebuild(typingctx, lengths, zc, zs, ac, a_s, px, py, dirty, start):  # type: ignore[no-untyped-def]
    """:func:`baselines.kernels._rebuild` of every lane from joint ``start`` (``< n``), in place.

    Lane ``l`` renormalises its joints from ``dirty[l]`` (int64, shape ``(LANES,)``) up; below,
    it recomputes the rotations and positions from the joints it holds (the same operations on
    the same values: the stored bits). ``ac, a_s`` (``(n, LANES)``) receive the absolute
    rotations, ``px, py`` (``(n + 1, LANES)``) the positions.
    """
    if not (isinstance(lengths, types.Array) and lengths.ndim == 1 and lengths.layout == "C"):
        return None
    if not all(_is_lane_array(a) for a in (zc, zs, ac, a_s, px, py)):
        return None
    if not _is_lane_array(dirty, types.int64) or not isinstance(start, types.Integer):
        return None
    signature = types.none(lengths, zc, zs, ac, a_s, px, py, dirty, start)

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        b = builder
        v = _Vectors(b)
        t = sig.args
        len_d, zc_d, zs_d, ac_d, as_d, px_d, py_d, dirty_d = (
            _data(context, b, t[k], args[k]) for k in range(8)
        )
        n = context.make_array(t[0])(context, b, args[0]).shape
        n = b.extract_value(n, 0)
        start_i = context.cast(b, args[8], t[8], types.int64)
        lanes = ir.Constant(_I64, LANES)
        zero, one = v.const(0.0), v.const(1.0)
        half, three = v.const(0.5), v.const(3.0)
        first_link = b.icmp_signed("==", start_i, ir.Constant(_I64, 0))
        below = b.select(first_link, ir.Constant(_I64, 0), b.sub(start_i, ir.Constant(_I64, 1)))
        below_row = b.mul(below, lanes)
        start_row = b.mul(start_i, lanes)
        begin = []
        dirties = []
        for g in range(GROUPS):
            at_below = _offset(b, below_row, g * WIDTH)
            at_start = _offset(b, start_row, g * WIDTH)
            begin.append([
                v.pick(first_link, one, v.load(ac_d, at_below)),
                v.pick(first_link, zero, v.load(as_d, at_below)),
                v.load(px_d, at_start),
                v.load(py_d, at_start),
            ])  # fmt: skip
            dirties.append(v.load(dirty_d, ir.Constant(_I64, g * WIDTH), _IVEC))
        entry = b.basic_block
        loop = b.append_basic_block("lane_rebuild.loop")
        done = b.append_basic_block("lane_rebuild.done")
        b.branch(loop)
        b.position_at_end(loop)
        j = b.phi(_I64)
        j.add_incoming(start_i, entry)
        phis = []
        for g in range(GROUPS):
            group = [b.phi(_VEC) for _ in range(4)]
            for phi, x in zip(group, begin[g], strict=True):
                phi.add_incoming(x, entry)
            phis.append(group)
        length = v.splat(b.load(b.gep(len_d, [j], inbounds=True)))
        first = b.icmp_signed("==", j, ir.Constant(_I64, 0))
        j_vec = v.splat(j)
        row = b.mul(j, lanes)
        next_row = b.add(row, lanes)
        ends = []
        for g in range(GROUPS):
            rot_c, rot_s, x, y = phis[g]
            at = _offset(b, row, g * WIDTH)
            c0 = v.load(zc_d, at)
            s0 = v.load(zs_d, at)
            scale = v.mul(half, v.sub(three, v.add(v.mul(c0, c0), v.mul(s0, s0))))
            renorm = b.icmp_signed(">=", j_vec, dirties[g])
            c = v.pick(renorm, v.mul(c0, scale), c0)
            sn = v.pick(renorm, v.mul(s0, scale), s0)
            new_c = v.pick(first, c, v.sub(v.mul(rot_c, c), v.mul(rot_s, sn)))
            new_s = v.pick(first, sn, v.add(v.mul(rot_c, sn), v.mul(rot_s, c)))
            x = v.add(x, v.mul(length, new_c))
            y = v.add(y, v.mul(length, new_s))
            v.store(c, zc_d, at)
            v.store(sn, zs_d, at)
            v.store(new_c, ac_d, at)
            v.store(new_s, as_d, at)
            at_next = _offset(b, next_row, g * WIDTH)
            v.store(x, px_d, at_next)
            v.store(y, py_d, at_next)
            ends.append([new_c, new_s, x, y])
        j_next = b.add(j, ir.Constant(_I64, 1))
        body = b.basic_block
        j.add_incoming(j_next, body)
        for g in range(GROUPS):
            for phi, x in zip(phis[g], ends[g], strict=True):
                phi.add_incoming(x, body)
        b.cbranch(b.icmp_signed("<", j_next, n), loop, done)
        b.position_at_end(done)
        return context.get_dummy_value()

    return signature, codegen
