"""One rewrite of CasADi SX functions: sines and cosines of angle differences from those
of the angles.

The closed loop evaluates, at every RODAS4 stage, sin and cos of the heading phi, of the
reference heading phi_r (the kinematics of robot and reference) and of their difference
(the tracking error phi~ inside the control law): three ``sincos`` calls where two
suffice, since

    sin(a - b) = sin a cos b - cos a sin b,    cos(a - b) = cos a cos b + sin a sin b.

:func:`share_angle_differences` rebuilds a function instruction by instruction and
replaces ``sin``/``cos`` of ``a - b`` by these products wherever the function takes
``sin`` or ``cos`` of both ``a`` and ``b`` anyway; ``casadi.cse`` then merges the new
sines and cosines with the existing ones. The products agree with the direct values to a
few units in the last place of 1 (an absolute, not relative, error of ~1e-16 when a ~ b).
"""

from __future__ import annotations

import casadi as ca

_UNARY_OR_BINARY = {  # the operations rebuilt with SX.unary / SX.binary
    getattr(ca, name)
    for name in dir(ca)
    if name.startswith("OP_")
    and name
    not in {
        "OP_INPUT",
        "OP_OUTPUT",
        "OP_CONST",
        "OP_PARAMETER",
        "OP_CALL",
    }
}


def share_angle_differences(f: ca.Function, either: bool = False) -> ca.Function:
    """``f`` (an SX function) with sin/cos of ``a - b`` computed from sin/cos of ``a`` and
    ``b`` where ``f`` already takes them (``either``: where it takes those of one of them:
    for the batch's law at a sample, whose reference heading b is the same in every lane
    of a group, so its sin and cos cost one call per group where the difference costs one
    per lane); ``f`` itself when there is nothing to share or it holds an instruction this
    rewrite does not know (e.g. a call)."""
    if not f.is_a("SXFunction"):
        return f
    n = f.n_instructions()
    ops = [f.instruction_id(k) for k in range(n)]
    args = [f.instruction_input(k) for k in range(n)]
    dest = [f.instruction_output(k) for k in range(n)]
    producer = _producers(ops, args, dest)
    if producer is None:
        return f
    trig = (ca.OP_SIN, ca.OP_COS)
    angles = {producer[k][0] for k in range(n) if ops[k] in trig}
    shared = {
        k
        for k in range(n)
        if ops[k] in trig
        and ops[producer[k][0]] == ca.OP_SUB
        and (any if either else all)(j in angles for j in producer[producer[k][0]])
    }
    if not shared:
        return f
    inputs = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    out_nz: list[list[ca.SX | None]] = [[None] * f.nnz_out(i) for i in range(f.n_out())]
    val: dict[int, ca.SX] = {}
    for k, op in enumerate(ops):
        if op == ca.OP_INPUT:
            val[k] = inputs[args[k][0]].nz[args[k][1]]
        elif op == ca.OP_CONST:
            val[k] = ca.SX(f.instruction_constant(k))
        elif op == ca.OP_OUTPUT:
            out_nz[dest[k][0]][dest[k][1]] = val[producer[k][0]]
        elif k in shared:
            a, b = (val[j] for j in producer[producer[k][0]])
            sa, ca_, sb, cb = ca.sin(a), ca.cos(a), ca.sin(b), ca.cos(b)
            val[k] = sa * cb - ca_ * sb if op == ca.OP_SIN else ca_ * cb + sa * sb
        elif len(args[k]) == 1:
            val[k] = ca.SX.unary(op, val[producer[k][0]])
        else:
            val[k] = ca.SX.binary(op, val[producer[k][0]], val[producer[k][1]])
    outs = []
    for i, nz in enumerate(out_nz):
        col = ca.vertcat(*[ca.SX(0) if v is None else v for v in nz]) if nz else ca.SX(0, 1)
        outs.append(ca.SX(f.sparsity_out(i), col))
    flat = ca.cse(ca.vertcat(*[ca.vec(o) for o in outs]))
    sizes = [0]
    for o in outs:
        sizes.append(sizes[-1] + o.numel())
    outs = [
        ca.reshape(part, o.size1(), o.size2())
        for part, o in zip(ca.vertsplit(flat, sizes), outs, strict=True)
    ]
    return ca.Function(f.name(), inputs, outs, f.name_in(), f.name_out())


def _producers(ops, args, dest) -> list[tuple[int, ...]] | None:
    """For each instruction, the instructions that produced its operands (the work
    vector's slots are reused, so the last writer of each slot); None when an operation
    is not one this rewrite rebuilds."""
    last: dict[int, int] = {}
    producer: list[tuple[int, ...]] = []
    for k, op in enumerate(ops):
        if op in (ca.OP_INPUT, ca.OP_CONST):
            producer.append(())
        elif op == ca.OP_OUTPUT or op in _UNARY_OR_BINARY:
            producer.append(tuple(last[w] for w in args[k]))
        else:
            return None
        if op != ca.OP_OUTPUT:
            last[dest[k][0]] = k
    return producer
