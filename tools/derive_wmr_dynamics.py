"""Development-time derivation of the wmr dynamics, eq. (5) of paper 1: tau = H(beta) dq/dt + G(beta, q).

Run ``python tools/derive_wmr_dynamics.py`` (needs sympy, which vsbot does not need at run time) to
regenerate the two checked-in copies of the model: ``plant_sim/wmr/model_generated.py`` (the plant's
truth, evaluated with the plant's parameters) and ``firmware/wmr/core/model_generated.py`` (the
firmware's nominal model, evaluated with its nominal parameters). They are the same code: the real
robot's firmware would carry its own copy too, and the two packages may not import each other.
``--check`` exits 1 when a checked-in copy differs from what this script writes (about 30 s of sympy).
Each copy ends with a stamp: the sha256 of this script and of the code above the stamp.
``--check-stamp`` (no sympy, instant; the suite runs it) exits 1 when a copy was edited by hand or this
script changed since the copies were written: the derivation is a function of this file alone, so an
unchanged script with an intact stamp means the copies are what ``--check`` would find. (A new sympy
version could print the same model differently; ``--check`` is the test for that.)

Model (Fig. 2 and Table 1 of paper 1), with every assumption the paper leaves open:

- Posture p = (x, y, theta) of C, the midpoint of the drive axle; body frame x forward, y left.
  q = (v, w): forward speed of C and yaw rate.
- Body: a uniform disc of mass M and diameter D (yaw inertia M D^2 / 8 about its centre of mass), centre
  of mass G at (a, b) in the body frame.
- Drive wheels: uniform discs of radius r and mass m on the axle at y = +-B, B = D / 2 (assumption: the
  wheels sit at the rim of the body, track width D). Spin inertia m r^2 / 2, inertia about a diameter
  m r^2 / 4. tau = (tau_R, tau_L), positive driving forward; right wheel at y = -B.
- Caster: the pivot is at (l, 0) (ahead of C); a massless rod of length d carries the auxiliary wheel
  (uniform disc, radius r_A, mass m_A) at pivot + d (cos beta, sin beta). beta is measured from the body x
  axis to the rod; the paper's caster equation beta_dot = (sin beta v - (d + l cos beta) w) / d is the
  no-side-slip condition of the caster wheel in exactly this geometry (derived below and asserted), and
  a caster trailing in forward motion sits at beta = pi.
- Pure rolling, no side slip (assumption iv), planar ground, no friction: constraint forces do no work,
  so with tau = 0 the kinetic energy is constant, and dT/dt = tau_R phi_R_dot + tau_L phi_L_dot.

Method: generalized coordinates xi = (x, y, theta, beta, phi_R, phi_L, psi) with the constraints
xi_dot = S(xi) q; Maggi's form of the Lagrange equations, S^T (d/dt dT/dxi_dot - dT/dxi) = S^T Q, where Q
has the wheel torques on phi_R, phi_L. That gives Hq(beta) q_dot + Gq(beta, q) = J tau with
J = [[1/r, 1/r], [B/r, -B/r]]; the paper's H and G are J^-1 Hq and J^-1 Gq.
"""

from __future__ import annotations

import ast
import hashlib
import itertools
import sys
from pathlib import Path

try:
    import sympy as sp
except ImportError:  # --check-stamp needs no sympy; the derivation does (derive() fails then, naming it)
    sp = None

ROOT = Path(__file__).resolve().parents[1]
GENERATED = (
    ROOT / "plant_sim" / "wmr" / "model_generated.py",
    ROOT / "firmware" / "wmr" / "core" / "model_generated.py",
)
PARAMETERS = ("M", "D", "a", "b", "r", "m", "l", "d", "r_A", "m_A")


def derive() -> dict[str, sp.Expr | sp.Matrix]:
    """H(beta) and G(beta, v, w) of eq. (5) and the kinetic-energy matrix, from the Lagrangian."""
    t = sp.symbols("t")
    params = sp.symbols(" ".join(PARAMETERS), positive=True)
    M, D, a, b, r, m, l, d, r_A, m_A = params
    xi = [sp.Function(n)(t) for n in ("x", "y", "theta", "beta", "phi_R", "phi_L", "psi")]
    v, w = sp.symbols("v w")
    T, caster = _kinetic_energy(t, params, xi)
    xi_dot_of_q, S = _constraints(params, xi, v, w)
    _check_caster_rolls(t, xi, xi_dot_of_q, caster)
    q_sym, T_sym, H, G, subs_motion = _reduced_dynamics(t, params, xi, T, S, v, w)
    # Nothing may depend on theta, x, y or the wheel angles: the dynamics are invariant in the plane.
    free = set().union(*(e.free_symbols for e in (*H, *G)))
    assert free <= {M, D, a, b, r, m, l, d, r_A, m_A, v, w, q_sym[3]}, free
    beta = sp.symbols("beta")
    return {
        "H": H.subs(q_sym[3], beta),
        "G": G.subs(q_sym[3], beta),
        "kinetic_energy_matrix": sp.hessian(T_sym.subs(subs_motion), (v, w))
        .subs(q_sym[3], beta)
        .applyfunc(sp.simplify),
    }


def _rot(angle):
    return sp.Matrix([[sp.cos(angle), -sp.sin(angle)], [sp.sin(angle), sp.cos(angle)]])


def _kinetic_energy(t, params, xi):
    """The robot's kinetic energy T over the generalised coordinates xi, and the caster's position."""
    M, D, a, b, r, m, l, d, r_A, m_A = params
    B = D / 2
    x, y, th, be, phR, phL, psi = xi
    C = sp.Matrix([x, y])
    G_pos = C + _rot(th) * sp.Matrix([a, b])
    wheel_R = C + _rot(th) * sp.Matrix([0, -B])
    wheel_L = C + _rot(th) * sp.Matrix([0, B])
    caster = C + _rot(th) * sp.Matrix([l + d * sp.cos(be), d * sp.sin(be)])

    def speed2(p):
        dp = p.diff(t)
        return (dp.T * dp)[0]

    I_body = M * D**2 / 8
    I_spin, I_diam = m * r**2 / 2, m * r**2 / 4
    I_spin_A, I_diam_A = m_A * r_A**2 / 2, m_A * r_A**2 / 4
    thd, bed = th.diff(t), be.diff(t)
    T = (
        M * speed2(G_pos) / 2
        + I_body * thd**2 / 2
        + m * (speed2(wheel_R) + speed2(wheel_L)) / 2
        + I_spin * (phR.diff(t) ** 2 + phL.diff(t) ** 2) / 2
        + 2 * I_diam * thd**2 / 2
        + m_A * speed2(caster) / 2
        + I_spin_A * psi.diff(t) ** 2 / 2
        + I_diam_A * (thd + bed) ** 2 / 2
    )
    return T, caster


def _constraints(params, xi, v, w):
    """xi_dot = S q: the rates of xi from q = (v, w); the caster rate from its lateral no-slip condition."""
    _, D, _, _, r, _, l, d, r_A, _ = params
    B = D / 2
    th, be = xi[2], xi[3]
    beta_dot = (sp.sin(be) * v - (d + l * sp.cos(be)) * w) / d
    caster_roll = v * sp.cos(be) + l * w * sp.sin(be)  # speed of the caster wheel along its heading
    xi_dot_of_q = [
        v * sp.cos(th),
        v * sp.sin(th),
        w,
        beta_dot,
        (v + B * w) / r,
        (v - B * w) / r,
        caster_roll / r_A,
    ]
    S = sp.Matrix([[sp.diff(e, v), sp.diff(e, w)] for e in xi_dot_of_q])
    return xi_dot_of_q, S


def _check_caster_rolls(t, xi, xi_dot_of_q, caster) -> None:
    """The caster wheel centre moves along its own heading only, for any q."""
    th, be = xi[2], xi[3]
    subs_rates = {sp.Derivative(c, t): e for c, e in zip(xi, xi_dot_of_q, strict=True)}
    caster_velocity = caster.diff(t).subs(subs_rates)
    heading_lateral = sp.Matrix([-sp.sin(th + be), sp.cos(th + be)])
    assert sp.simplify((caster_velocity.T * heading_lateral)[0]) == 0, "caster kinematics inconsistent"


def _lagrange_terms(t, xi, T):
    """d/dt dT/dxi_dot - dT/dxi with xi, xi_dot, xi_ddot as plain symbols: (q, qd, qdd symbols, T, terms)."""
    q_sym = sp.symbols("X Y TH BE PR PL PS")
    qd_sym = sp.symbols("Xd Yd THd BEd PRd PLd PSd")
    qdd_sym = sp.symbols("Xdd Ydd THdd BEdd PRdd PLdd PSdd")
    to_sym = {}
    for c, sd, sdd in zip(xi, qd_sym, qdd_sym, strict=True):
        to_sym[sp.Derivative(c, (t, 2))] = sdd
        to_sym[sp.Derivative(c, t)] = sd
    T_sym = T.subs(to_sym)
    T_sym = T_sym.subs(dict(zip(xi, q_sym, strict=True)))
    lagrange = []
    for s_, sd in zip(q_sym, qd_sym, strict=True):
        dT_dqd = sp.diff(T_sym, sd)
        # d/dt of dT/dqd along the motion: chain rule over q and qd.
        ddt = sum(sp.diff(dT_dqd, a_) * b_ for a_, b_ in zip(q_sym, qd_sym, strict=True)) + sum(
            sp.diff(dT_dqd, a_) * b_ for a_, b_ in zip(qd_sym, qdd_sym, strict=True)
        )
        lagrange.append(ddt - sp.diff(T_sym, s_))
    return q_sym, qd_sym, qdd_sym, T_sym, sp.Matrix(lagrange)


def _reduced_dynamics(t, params, xi, T, S, v, w):
    """The Lagrange terms with the constraints substituted, projected by S^T, as H q_dot + G = tau."""
    D, r = params[1], params[4]
    B = D / 2
    vd, wd = sp.symbols("v_dot w_dot")
    q_sym, qd_sym, qdd_sym, T_sym, lagrange = _lagrange_terms(t, xi, T)
    S_sym = S.subs(dict(zip(xi, q_sym, strict=True)))
    qvec = sp.Matrix([v, w])
    qd_vec = sp.Matrix([vd, wd])
    xi_dot = S_sym * qvec
    # xi_ddot = S q_dot + S_dot q, with S_dot from the chain rule.
    S_dot = sp.zeros(*S_sym.shape)
    for i in range(S_sym.rows):
        for j in range(S_sym.cols):
            S_dot[i, j] = sum(sp.diff(S_sym[i, j], q_sym[k]) * xi_dot[k] for k in range(len(q_sym)))
    xi_ddot = S_sym * qd_vec + S_dot * qvec
    subs_motion = {**dict(zip(qd_sym, xi_dot, strict=True)), **dict(zip(qdd_sym, xi_ddot, strict=True))}
    reduced = (S_sym.T * lagrange.subs(subs_motion)).applyfunc(sp.expand)
    Hq = sp.Matrix([[reduced[i].coeff(qd) for qd in (vd, wd)] for i in range(2)]).applyfunc(sp.simplify)
    Gq = (reduced - Hq * qd_vec).applyfunc(lambda e: sp.simplify(sp.expand(e)))
    J = sp.Matrix([[1 / r, 1 / r], [B / r, -B / r]])
    H = (J.inv() * Hq).applyfunc(sp.simplify)
    G = (J.inv() * Gq).applyfunc(sp.simplify)
    return q_sym, T_sym, H, G, subs_motion


def _emit_function(name: str, doc: str, args: str, matrix: sp.Matrix) -> list[str]:
    """One function returning ``matrix`` as a tuple of rows, common subexpressions computed once."""
    cells = [matrix[i, j] for i in range(matrix.rows) for j in range(matrix.cols)]
    replacements, reduced = sp.cse(cells, symbols=sp.numbered_symbols("c"))
    lines = [f"def {name}({args}):", f'    """{doc}"""', "    M, D, a, b, r, m, l, d, r_A, m_A = params"]
    for symbol, expression in replacements:
        lines.append(f"    {symbol} = {sp.pycode(expression).replace('math.', '')}")
    code = [sp.pycode(e).replace("math.", "") for e in reduced]
    rows = []
    for i in range(matrix.rows):
        row = code[i * matrix.cols : (i + 1) * matrix.cols]
        rows.append("(" + ", ".join(row) + ("," if len(row) == 1 else "") + ")")
    lines.append("    return (" + ", ".join(rows) + ")")
    return _split_constants("\n".join(lines), name, doc, tuple(a for a in args.split(", ") if a != "params"))


def _names(node: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}


def _split_constants(source: str, name: str, doc: str, args: tuple[str, ...]) -> list[str]:
    """Split one straight-line function of (args, params) into what depends on params only and the rest.

    The plant and the firmware evaluate H and G several times per tick with the same parameters, and half
    of the arithmetic depends on the parameters alone. Every such subexpression (a subtree of the
    function's syntax tree, so evaluated exactly as before: the same bits) moves into
    ``{name}_constants(params)``, computed once per parameter set; ``{name}_with(args, constants)`` does
    the rest per call, and ``{name}(args, params)`` composes the two.
    """
    func = ast.parse(source).body[0]
    known = set(PARAMETERS)  # names whose value depends on params only
    hoisted: list[str] = []  # the assignments of the constants function, in order
    numbers = itertools.count()

    def fold(node: ast.AST) -> ast.AST:
        names = _names(node)
        if isinstance(node, ast.BinOp | ast.UnaryOp) and names and names <= known:
            symbol = f"k{next(numbers)}"
            hoisted.append(f"{symbol} = {ast.unparse(node)}")
            known.add(symbol)
            return ast.Name(symbol, ast.Load())
        for field, value in ast.iter_fields(node):
            if isinstance(value, ast.AST):
                setattr(node, field, fold(value))
            elif isinstance(value, list):
                setattr(node, field, [fold(v) if isinstance(v, ast.AST) else v for v in value])
        return node

    per_call: list[ast.stmt] = []
    for statement in func.body:
        if isinstance(statement, ast.Expr) or (
            isinstance(statement, ast.Assign) and isinstance(statement.targets[0], ast.Tuple)
        ):
            continue  # the docstring and the unpacking of params
        if isinstance(statement, ast.Assign) and _names(statement.value) <= known:
            target = statement.targets[0].id
            hoisted.append(f"{target} = {ast.unparse(statement.value)}")
            known.add(target)
            continue
        per_call.append(fold(statement))
    needed = {n for s in per_call for n in _names(s)} & known
    order = [*PARAMETERS, *(h.split(" = ")[0] for h in hoisted)]
    constants = ", ".join(n for n in order if n in needed)
    arglist = ", ".join(args)
    return [
        f"def {name}_constants(params):",
        f'    """What {name}_with needs of params: evaluate once per parameter set."""',
        "    " + ", ".join(PARAMETERS) + " = params",
        *(f"    {h}" for h in hoisted),
        f"    return ({constants})",
        "",
        "",
        f"def {name}_with({arglist}, constants):",
        f'    """{doc} ``constants``: {name}_constants(params)."""',
        f"    {constants} = constants",
        *(f"    {ast.unparse(s)}" for s in per_call),
        "",
        "",
        f"def {name}({arglist}, params):",
        f'    """{doc}"""',
        f"    return {name}_with({arglist}, {name}_constants(params))",
        "",
        "",
    ]


def generate() -> str:
    result = derive()
    header = [
        '"""GENERATED by tools/derive_wmr_dynamics.py from the Lagrangian of the wmr; do not edit.',
        "",
        "tau = H(beta) q_dot + G(beta, q); q = (v [m/s], w [rad/s]); tau = (tau_R, tau_L) [N m], positive driving",
        "forward; kinetic energy T = q^T K(beta) q / 2 [J]. params = (M, D, a, b, r, m, l, d, r_A, m_A) in SI units",
        "(Table 1 of paper 1). Model and every assumption: tools/derive_wmr_dynamics.py.",
        "",
        "Each f(..., params) is f_with(..., f_constants(params)): a loop that evaluates f many times with the",
        "same parameters computes f_constants once (the same bits as f, about half the work per call).",
        '"""',
        "",
        "# ruff: noqa",
        "from math import cos, sin",
        "",
        "",
    ]
    body = (
        _emit_function("inertia_matrix", "H(beta) [kg m] as ((H11, H12), (H21, H22)).", "beta, params", result["H"])
        + _emit_function(
            "coriolis_vector", "G(beta, q) [N m] as ((G1,), (G2,)).", "beta, v, w, params", result["G"]
        )
        + _emit_function(
            "kinetic_energy_matrix", "K(beta) [kg, kg m, kg m^2]: T = q^T K q / 2.", "beta, params",
            result["kinetic_energy_matrix"],
        )
    )
    return stamped("\n".join(header + body).rstrip() + "\n")


STAMP_PREFIX = "# stamp: "


def _sha256(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def stamped(code: str) -> str:
    """``code`` with its stamp line: which script wrote it (sha256 of this file) and what (sha256 of code)."""
    script = _sha256(Path(__file__).read_text())
    return f"{code}{STAMP_PREFIX}derivation sha256 {script}, code sha256 {_sha256(code)}\n"


def stamp_problem(path: Path) -> str | None:
    """Why ``path``'s stamp says it is not this script's current output (None: it is)."""
    if not path.exists():
        return f"{path} is missing"
    code, _, stamp = path.read_text().rstrip("\n").rpartition("\n")
    code += "\n"
    if not stamp.startswith(STAMP_PREFIX):
        return f"{path} has no stamp line at its end"
    if stamped(code) == path.read_text():
        return None
    if f"code sha256 {_sha256(code)}" not in stamp:
        return f"{path} was edited after it was generated (its code does not match its stamp)"
    return f"{path} was generated by another version of tools/derive_wmr_dynamics.py"


def main() -> None:
    if "--check-stamp" in sys.argv:
        problems = [problem for path in GENERATED if (problem := stamp_problem(path))]
        for problem in problems:
            sys.stderr.write(f"{problem}; run python tools/derive_wmr_dynamics.py\n")
        sys.exit(1 if problems else 0)
    if sp is None:
        sys.exit("tools/derive_wmr_dynamics.py needs sympy: pip install -e '.[test]'")
    source = generate()
    if "--check" in sys.argv:
        stale = [str(path) for path in GENERATED if not path.exists() or path.read_text() != source]
        if stale:
            sys.stderr.write(f"out of date: {', '.join(stale)}; run python tools/derive_wmr_dynamics.py\n")
        sys.exit(1 if stale else 0)
    for path in GENERATED:
        path.write_text(source)


if __name__ == "__main__":
    main()
