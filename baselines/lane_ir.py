"""One round of the lane kernel as explicit LLVM vector code (a numba intrinsic).

:func:`baselines.lanes.solve_cyclic_lanes` keeps :data:`LANES` rows side by side; everything
it does between two row changes, one round (:func:`lane_round`: the rebuild of positions, a
pass of cycles and each lane's counters), is written here as LLVM IR on ``<4 x double>``
vectors, one vector per :data:`WIDTH` lanes, :data:`GROUPS` vectors interleaved so that one
group's dependency chain fills another's wait. Each lane does exactly the operations of
:func:`baselines.kernels.cyclic_kernel` in its order (IEEE add, multiply, divide, square root
and ``copysign`` give the same bits in a vector as in a scalar register; no fused
multiply-add is emitted), with ``select`` where the one-row kernel branches: an idle lane
computes a cycle and throws it away.

Why IR and not numba code that LLVM vectorises: the earlier straight-line version (every lane
written out, LLVM's SLP vectoriser switched on for it) kept the lanes' running state in
registers only partly, took the per-lane selects apart lane by lane, and compiled for about
13 s. Here the state lives in vector registers (``phi`` nodes) for the whole pass, the lanes'
counters in vectors too, and the kernel compiles in about a second (a cold ``solve_batch``
under 2 s).

Layout: every per-lane array is C-contiguous with the lanes last, ``(rows, LANES)`` float64,
element ``[r, l]`` at ``r * LANES + l``; the callers allocate them so (``lane_work``).
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["FIELDS", "GROUPS", "LANES", "WIDTH", "lane_round"]

WIDTH = 4
"""Doubles per vector (AVX2)."""
GROUPS = 2
"""Vectors of lanes interleaved per thread."""
LANES = WIDTH * GROUPS
"""Rows side by side per thread."""

# The fields of a lane's state, rows of a (FIELDS, LANES) float64 array (integers are exact in
# a double, and the counters share the lanes' vectors): end point, target, iCCD window, lowest
# joint moved since the last rebuild (n: none), cycles, position updates, joint moves, holds a
# row (1.0 / 0.0), reached the target (1.0 / 0.0), took its row since the last round (1.0 / 0.0:
# its joints are cos q0 and sin q0, its dirty joint 0, its end point not yet known).
EX, EY, TX, TY, WINDOW, DIRTY, CYCLES, UPDATES, MOVES, LIVE, REACHED, FRESH = range(12)
FIELDS = 12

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


class _Round:
    """The IR of one :func:`lane_round`: the arrays' data pointers and the shared constants."""

    def __init__(self, context, builder: ir.IRBuilder, sig, args) -> None:  # type: ignore[no-untyped-def]
        b = builder
        self.b = b
        self.v = v = _Vectors(b)
        t = sig.args
        (self.lengths, self.zc, self.zs, self.ac, self.a_s, self.px, self.py, self.state) = (
            _data(context, b, t[k], args[k]) for k in range(8)
        )
        self.n = b.extract_value(context.make_array(t[0])(context, b, args[0]).shape, 0)
        self.n_f = b.sitofp(self.n, _F64)
        self.n_v = v.splat(self.n_f)
        cos_step = context.cast(b, args[8], t[8], types.float64)
        self.cs = v.splat(cos_step)
        self.ss = v.splat(context.cast(b, args[9], t[9], types.float64))
        self.csq = v.splat(b.fmul(cos_step, cos_step))
        self.lim = v.splat(context.cast(b, args[10], t[10], types.float64))
        self.cap = v.splat(b.sitofp(context.cast(b, args[11], t[11], types.int64), _F64))
        self.clamp = v.mask(args[12])
        self.iccd = v.mask(args[13])
        self.positive = v.cmp(">=", self.cs, v.const(0.0))
        self.lanes = ir.Constant(_I64, LANES)

    def field(self, f: int, g: int) -> ir.Value:
        return ir.Constant(_I64, f * LANES + g * WIDTH)

    def get(self, f: int, g: int) -> ir.Value:
        return self.v.load(self.state, self.field(f, g))

    def put(self, value: ir.Value, f: int, g: int) -> None:
        self.v.store(value, self.state, self.field(f, g))

    def smallest(self, vectors: list[ir.Value]) -> ir.Value:
        """The smallest element of ``vectors`` (doubles holding integers), as an i64."""
        b, v = self.b, self.v
        low = vectors[0]
        for x in vectors[1:]:
            low = v.pick(v.cmp("<", x, low), x, low)
        out = b.extract_element(low, ir.Constant(_I32, 0))
        for k in range(1, WIDTH):
            x = b.extract_element(low, ir.Constant(_I32, k))
            out = b.select(b.fcmp_ordered("<", x, out), x, out)
        return b.fptosi(out, _I64)

    def loop(self, name: str, start: ir.Value, values: list[list[ir.Value]]):  # type: ignore[no-untyped-def]
        """Open a loop block: its i64 counter and the ``phi`` of every group's running values."""
        b = self.b
        entry = b.basic_block
        body = b.append_basic_block(f"lane_round.{name}")
        b.branch(body)
        b.position_at_end(body)
        counter = b.phi(_I64)
        counter.add_incoming(start, entry)
        phis = []
        for group in values:
            phis.append([b.phi(x.type) for x in group])
            for phi, x in zip(phis[-1], group, strict=True):
                phi.add_incoming(x, entry)
        return counter, phis

    def close(self, name: str, counter, following, phis, ends, more) -> None:  # type: ignore[no-untyped-def]
        """Close a loop opened by :meth:`loop`: repeat while ``more``, else go on after it."""
        b = self.b
        latch = b.basic_block
        counter.add_incoming(following, latch)
        for group_phis, group_ends in zip(phis, ends, strict=True):
            for phi, x in zip(group_phis, group_ends, strict=True):
                phi.add_incoming(x, latch)
        after = b.append_basic_block(f"lane_round.{name}.done")
        b.cbranch(more, counter.parent, after)
        b.position_at_end(after)

    def rebuild(self, start: ir.Value, dirties: list[ir.Value]) -> None:
        """:func:`baselines.kernels._rebuild` of every lane from joint ``start`` (``< n``).

        Lane ``l`` renormalises its joints from its ``dirty`` up; below, it recomputes the
        rotations and positions from the joints it holds (the same operations on the same
        values: the stored bits).
        """
        b, v = self.b, self.v
        zero, one = v.const(0.0), v.const(1.0)
        half, three = v.const(0.5), v.const(3.0)
        first_link = b.icmp_signed("==", start, ir.Constant(_I64, 0))
        below = b.select(first_link, ir.Constant(_I64, 0), b.sub(start, ir.Constant(_I64, 1)))
        below_row = b.mul(below, self.lanes)
        start_row = b.mul(start, self.lanes)
        begin = []
        for g in range(GROUPS):
            at_below = _offset(b, below_row, g * WIDTH)
            at_start = _offset(b, start_row, g * WIDTH)
            begin.append([
                v.pick(first_link, one, v.load(self.ac, at_below)),
                v.pick(first_link, zero, v.load(self.a_s, at_below)),
                v.load(self.px, at_start),
                v.load(self.py, at_start),
            ])  # fmt: skip
        j, phis = self.loop("rebuild", start, begin)
        length = v.splat(b.load(b.gep(self.lengths, [j], inbounds=True)))
        first = b.icmp_signed("==", j, ir.Constant(_I64, 0))
        fj = v.splat(b.sitofp(j, _F64))
        row = b.mul(j, self.lanes)
        next_row = b.add(row, self.lanes)
        ends = []
        for g in range(GROUPS):
            rot_c, rot_s, x, y = phis[g]
            at = _offset(b, row, g * WIDTH)
            c0 = v.load(self.zc, at)
            s0 = v.load(self.zs, at)
            scale = v.mul(half, v.sub(three, v.add(v.mul(c0, c0), v.mul(s0, s0))))
            renorm = v.cmp(">=", fj, dirties[g])
            c = v.pick(renorm, v.mul(c0, scale), c0)
            sn = v.pick(renorm, v.mul(s0, scale), s0)
            new_c = v.pick(first, c, v.sub(v.mul(rot_c, c), v.mul(rot_s, sn)))
            new_s = v.pick(first, sn, v.add(v.mul(rot_c, sn), v.mul(rot_s, c)))
            x = v.add(x, v.mul(length, new_c))
            y = v.add(y, v.mul(length, new_s))
            v.store(c, self.zc, at)
            v.store(sn, self.zs, at)
            v.store(new_c, self.ac, at)
            v.store(new_s, self.a_s, at)
            at_next = _offset(b, next_row, g * WIDTH)
            v.store(x, self.px, at_next)
            v.store(y, self.py, at_next)
            ends.append([new_c, new_s, x, y])
        j_next = b.add(j, ir.Constant(_I64, 1))
        self.close("rebuild", j, j_next, phis, ends, b.icmp_signed("<", j_next, self.n))

    def cycle(self, i, fi, row, g, values, fixed):  # type: ignore[no-untyped-def]
        """Lane group ``g``'s cycle at joint ``i``: ``cyclic_kernel``'s ``_cycle`` and target test.

        ``values`` are the running (end point, running mask, hit joint, lowest joint moved,
        moves), ``fixed`` the target and the lowest joint of each lane's pass; a lane that does
        not run, or whose pass stops above ``i``, computes the cycle and keeps its values.
        """
        b, v = self.b, self.v
        zero, one = v.const(0.0), v.const(1.0)
        ex, ey, run, hit_at, dirty, moves = values
        tx, ty, low = fixed
        at = _offset(b, row, g * WIDTH)
        act = v.both(run, v.cmp(">=", fi, low))
        bx = v.load(self.px, at)
        by = v.load(self.py, at)
        zci = v.load(self.zc, at)
        zsi = v.load(self.zs, at)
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
        cp = v.mul(self.csq, prod)
        negative_d = v.cmp("<", d, zero)
        clamped = v.both(
            self.clamp,
            v.either(
                v.both(self.positive, v.either(negative_d, v.cmp("<", dd, cp))),
                v.both(v.both(v.negate(self.positive), negative_d), v.cmp(">", dd, cp)),
            ),
        )
        rs_clamp = v.copysign(self.ss, c)
        ex_clamp = v.sub(v.add(bx, v.mul(self.cs, ux)), v.mul(rs_clamp, uy))
        ey_clamp = v.add(v.add(by, v.mul(rs_clamp, ux)), v.mul(self.cs, uy))
        inv_w = v.div(one, v.sqrt(ww))
        norm_u = v.sqrt(uu)
        k = v.mul(norm_u, inv_w)
        ex_free = v.add(bx, v.mul(wx, k))
        ey_free = v.add(by, v.mul(wy, k))
        inv = v.div(inv_w, norm_u)
        rc = v.pick(clamped, self.cs, v.mul(d, inv))
        rs = v.pick(clamped, rs_clamp, v.mul(c, inv))
        ex = v.pick(moved, v.pick(clamped, ex_clamp, ex_free), ex)
        ey = v.pick(moved, v.pick(clamped, ey_clamp, ey_free), ey)
        zc_new = v.sub(v.mul(zci, rc), v.mul(zsi, rs))
        zs_new = v.add(v.mul(zci, rs), v.mul(zsi, rc))
        dx = v.sub(ex, tx)
        dy = v.sub(ey, ty)
        hit = v.both(act, v.cmp("<", v.add(v.mul(dx, dx), v.mul(dy, dy)), self.lim))
        v.store(v.pick(moved, zc_new, zci), self.zc, at)
        v.store(v.pick(moved, zs_new, zsi), self.zs, at)
        return [
            ex, ey, v.both(run, v.negate(hit)), v.pick(hit, fi, hit_at),
            v.pick(moved, fi, dirty), v.add(moves, v.pick(moved, one, zero)),
        ]  # fmt: skip

    def run(self) -> ir.Value:
        """The round; returns the bit mask of the lanes that finished their row in it."""
        b, v = self.b, self.v
        zero, one, n_v = v.const(0.0), v.const(1.0), self.n_v
        live = [v.cmp("!=", self.get(LIVE, g), zero) for g in range(GROUPS)]
        dirties = [v.pick(live[g], self.get(DIRTY, g), n_v) for g in range(GROUPS)]
        # The rebuild, from the lowest joint any lane moved (none: no rebuild).
        start = self.smallest(dirties)
        rebuild = b.append_basic_block("lane_round.rebuild.enter")
        passing = b.append_basic_block("lane_round.pass.enter")
        b.cbranch(b.icmp_signed("<", start, self.n), rebuild, passing)
        b.position_at_end(rebuild)
        self.rebuild(start, dirties)
        b.branch(passing)
        b.position_at_end(passing)
        # Each lane's pass: from n - 1 down to n - min(window, cycles left); the end point is
        # the rebuilt chain's where the lane moved a joint. A row that starts within the limit
        # (or with a cap of 0) runs no cycle, as in cyclic_kernel; if no lane runs, the pass is
        # one idle cycle.
        end_row = b.mul(self.n, self.lanes)
        begin = []
        fixed = []
        lows = []
        runs = []
        for g in range(GROUPS):
            rebuilt = v.cmp("<", dirties[g], n_v)
            at_end = _offset(b, end_row, g * WIDTH)
            ex = v.pick(rebuilt, v.load(self.px, at_end), self.get(EX, g))
            ey = v.pick(rebuilt, v.load(self.py, at_end), self.get(EY, g))
            tx, ty = self.get(TX, g), self.get(TY, g)
            dx = v.sub(ex, tx)
            dy = v.sub(ey, ty)
            within = v.cmp("<", v.add(v.mul(dx, dx), v.mul(dy, dy)), self.lim)
            no_cycle = v.either(within, v.cmp("<=", self.cap, zero))
            at_start = v.both(v.cmp("!=", self.get(FRESH, g), zero), no_cycle)
            runs.append(v.both(live[g], v.negate(at_start)))
            window = self.get(WINDOW, g)
            left = v.sub(self.cap, self.get(CYCLES, g))
            low = v.sub(n_v, v.pick(v.cmp("<", left, window), left, window))
            lows.append(v.pick(runs[g], low, n_v))
            begin.append([ex, ey, runs[g], v.const(-1.0), n_v, zero])
            fixed.append([tx, ty, low])
        lowest = self.smallest(lows)
        top = b.sub(self.n, ir.Constant(_I64, 1))
        i, phis = self.loop("pass", top, begin)
        fi = v.splat(b.sitofp(i, _F64))
        row = b.mul(i, self.lanes)
        ends = [self.cycle(i, fi, row, g, phis[g], fixed[g]) for g in range(GROUPS)]
        running = ends[0][2]
        for g in range(1, GROUPS):
            running = v.either(running, ends[g][2])
        i_next = b.sub(i, ir.Constant(_I64, 1))
        more = b.and_(self.any(running), b.icmp_signed(">=", i_next, lowest))
        self.close("pass", i, i_next, phis, ends, more)
        # Each lane's counters: its cycles are the joints from n - 1 to where it stopped.
        finished = ir.Constant(_I64, 0)
        for g in range(GROUPS):
            ex, ey, _, hit_at, dirty, moves = ends[g]
            hit = v.cmp(">=", hit_at, zero)
            count = v.pick(runs[g], v.sub(n_v, v.pick(hit, hit_at, fixed[g][2])), zero)
            cycles = v.add(self.get(CYCLES, g), count)
            updates = v.mul(v.mul(count, v.add(count, one)), v.const(0.5))
            window = self.get(WINDOW, g)
            turned = v.pick(v.cmp("<", window, n_v), v.add(window, one), one)
            self.put(ex, EX, g)
            self.put(ey, EY, g)
            self.put(v.pick(v.both(live[g], self.iccd), turned, window), WINDOW, g)
            self.put(dirty, DIRTY, g)
            self.put(cycles, CYCLES, g)
            self.put(v.add(self.get(UPDATES, g), updates), UPDATES, g)
            self.put(v.add(self.get(MOVES, g), moves), MOVES, g)
            self.put(v.pick(v.both(live[g], hit), one, zero), REACHED, g)
            self.put(zero, FRESH, g)
            stop = v.either(v.negate(runs[g]), v.either(hit, v.cmp(">=", cycles, self.cap)))
            done = v.both(live[g], stop)
            bits = b.zext(self._bits(done), _I64)
            finished = b.or_(finished, b.shl(bits, ir.Constant(_I64, g * WIDTH)))
        return finished

    def _bits(self, mask: ir.Value) -> ir.Value:
        signs = self.b.icmp_signed("<", mask, ir.Constant(_IVEC, 0))
        return self.b.bitcast(signs, ir.IntType(WIDTH))

    def any(self, mask: ir.Value) -> ir.Value:
        return self.b.icmp_unsigned("!=", self._bits(mask), ir.Constant(ir.IntType(WIDTH), 0))


@intrinsic
def lane_round(typingctx, lengths, zc, zs, ac, a_s, px, py, state, cos_step, sin_step, limit_sq,
               max_cycles, clamp, iccd):  # type: ignore[no-untyped-def]  # fmt: skip
    """One round of every lane, in place; returns the bit mask of the lanes whose row finished.

    A round is what :func:`baselines.kernels.cyclic_kernel` does between two passes and the
    pass itself: the rebuild from the lowest joint a lane moved (:meth:`_Round.rebuild`), one
    pass of each lane with a row (``state``'s ``LIVE``), from joint ``n - 1`` down to where its
    window or the cap stops it, or to where it reaches the target, and the lane's counters and
    window. The pass runs until the lowest joint of any lane; the lanes whose own pass has
    ended idle. ``zc, zs, ac, a_s`` have shape ``(n, LANES)``, ``px, py`` ``(n + 1, LANES)``,
    ``state`` ``(FIELDS, LANES)``; at least one lane must hold a row. A lane that took its row
    since the last round (``FRESH``: its joints ``cos q0, sin q0``, its ``DIRTY`` 0) is rebuilt
    from joint 0 like the others, then tested at its start: within the limit (or with a cap of
    0) it runs no cycle. A row has finished once it reached the target or the cap, or finished
    at its start (bit ``l`` of the result: lane ``l``).
    """
    if not (isinstance(lengths, types.Array) and lengths.ndim == 1 and lengths.layout == "C"):
        return None
    if not all(_is_lane_array(a) for a in (zc, zs, ac, a_s, px, py, state)):
        return None
    if not all(isinstance(a, types.Float) for a in (cos_step, sin_step, limit_sq)):
        return None
    if not isinstance(max_cycles, types.Integer):
        return None
    if not all(isinstance(a, types.Boolean) for a in (clamp, iccd)):
        return None
    signature = types.int64(lengths, zc, zs, ac, a_s, px, py, state, cos_step, sin_step,
                            limit_sq, max_cycles, clamp, iccd)  # fmt: skip

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return _Round(context, builder, sig, args).run()

    return signature, codegen
