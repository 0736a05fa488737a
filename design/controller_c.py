"""The tuned controller as dependency-free C99: ``gainbench_controller.h`` and ``.c``.

The C is written from the same CasADi expressions the simulator compiles
(``ClosedLoop.tracking_controller`` and the trajectory), with the design's gains, nominal payload and
torque limits folded in as constants. Each expression graph is written out instruction by instruction
(CasADi's own list, ``Function.instruction_id``), into a local work array: the code needs only libm,
allocates nothing, has no writable globals and is re-entrant. CasADi's code generator would do the
arithmetic alike, but it also emits its own exported entry points (work sizes, checkout counters)
that a real-time loop does not want beside the two of the API.

The API, exactly as issue 22 fixed it::

    #define GB_NUM_JOINTS n
    int gb_reference(double t, double q_d[], double v_d[], double a_d[]);
    int gb_torque(const double q[], const double v[], const double q_d[],
                  const double v_d[], const double a_d[], double tau[]);
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..sim.errors import ConfigError

__all__ = ["HEADER_NAME", "SOURCE_NAME", "STRICT_C_FLAGS", "CSources", "ControllerTerms", "c_number", "c_function", "controller_terms",
           "c_sources"]

HEADER_NAME = "gainbench_controller.h"
SOURCE_NAME = "gainbench_controller.c"
STRICT_C_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2")
"""The flags the exported C is written to compile under without a warning (the tests and the
benchmark build it with them)."""

_UNARY = {
    "OP_ASSIGN": "{0}", "OP_NEG": "(-{0})", "OP_TWICE": "(2.*{0})", "OP_SQ": "({0}*{0})", "OP_INV": "(1./{0})",
    "OP_SQRT": "sqrt({0})", "OP_EXP": "exp({0})", "OP_LOG": "log({0})", "OP_SIN": "sin({0})",
    "OP_COS": "cos({0})", "OP_TAN": "tan({0})", "OP_ASIN": "asin({0})", "OP_ACOS": "acos({0})",
    "OP_ATAN": "atan({0})", "OP_SINH": "sinh({0})", "OP_COSH": "cosh({0})", "OP_TANH": "tanh({0})",
    "OP_ASINH": "asinh({0})", "OP_ACOSH": "acosh({0})", "OP_ATANH": "atanh({0})", "OP_FABS": "fabs({0})",
    "OP_FLOOR": "floor({0})", "OP_CEIL": "ceil({0})", "OP_ERF": "erf({0})", "OP_LOG1P": "log1p({0})",
    "OP_EXPM1": "expm1({0})", "OP_NOT": "(double)(!{0})",
    # CasADi's sign: -1, 0 or 1, and NaN stays NaN
    "OP_SIGN": "({0}<0 ? -1. : ({0}>0 ? 1. : {0}))",
}
_BINARY = {
    "OP_ADD": "({0}+{1})", "OP_SUB": "({0}-{1})", "OP_MUL": "({0}*{1})", "OP_DIV": "({0}/{1})",
    "OP_POW": "pow({0},{1})", "OP_CONSTPOW": "pow({0},{1})", "OP_ATAN2": "atan2({0},{1})",
    "OP_FMIN": "fmin({0},{1})", "OP_FMAX": "fmax({0},{1})", "OP_FMOD": "fmod({0},{1})",
    "OP_REMAINDER": "remainder({0},{1})", "OP_COPYSIGN": "copysign({0},{1})", "OP_HYPOT": "hypot({0},{1})",
    "OP_LT": "(double)({0}<{1})", "OP_LE": "(double)({0}<={1})", "OP_EQ": "(double)({0}=={1})",
    "OP_NE": "(double)({0}!={1})", "OP_AND": "(double)({0}&&{1})", "OP_OR": "(double)({0}||{1})",
    "OP_IF_ELSE_ZERO": "({0} ? {1} : 0.)",
}
_OPS = {getattr(ca, name): name for name in (*_UNARY, *_BINARY, "OP_CONST", "OP_INPUT", "OP_OUTPUT")
        if hasattr(ca, name)}


def c_number(value: float) -> str:
    """A C99 literal that reads back as exactly ``value`` (shortest round trip; HUGE_VAL, NAN).

    Parameters
    ----------
    value : float
        The constant.

    Returns
    -------
    str
        The C text.
    """
    if math.isnan(value):
        return "NAN"
    if math.isinf(value):
        return "HUGE_VAL" if value > 0 else "(-HUGE_VAL)"
    text = repr(float(value))
    return text if any(c in text for c in ".e") else text + "."


def c_function(fn: ca.Function, name: str, inputs: list[str], outputs: list[str]) -> str:
    """The body of ``static void name(inputs..., outputs...)`` computing ``fn``, one C statement per
    instruction of CasADi's own evaluation order, in a local work array.

    Parameters
    ----------
    fn : casadi.Function
        An SX function with dense inputs; its outputs are densified.
    name : str
        The C function's name (static).
    inputs : list of str
        C parameter declarations of the inputs, e.g. ``"const double q[]"`` or ``"double t"``; a
        scalar input (``double t``) is read as such.
    outputs : list of str
        C parameter names of the outputs (``double NAME[]``).

    Returns
    -------
    str
        The C definition.

    Raises
    ------
    ConfigError
        If the expression uses an operation this writer does not know (named in the message).
    """
    if not fn.is_a("SXFunction"):
        fn = fn.expand()
    symbols = [ca.SX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
    fn = ca.Function(name, symbols, [ca.densify(out) for out in fn.call(symbols)])
    in_names = [declaration.split()[-1].rstrip("[]") for declaration in inputs]
    scalar = ["[" not in declaration for declaration in inputs]
    lines = [f"static void {name}({', '.join([*inputs, *(f'double {o}[]' for o in outputs)])})", "{"]
    work = fn.sz_w()
    if work:
        lines.append(f"    double w[{work}];")
    lines += [f"    (void){n};" for n in in_names]
    for k in range(fn.n_instructions()):
        op = _OPS.get(fn.instruction_id(k))
        args, res = fn.instruction_input(k), fn.instruction_output(k)
        if op == "OP_CONST":
            lines.append(f"    w[{res[0]}] = {c_number(fn.instruction_constant(k))};")
        elif op == "OP_INPUT":
            source = in_names[args[0]] if scalar[args[0]] else f"{in_names[args[0]]}[{args[1]}]"
            lines.append(f"    w[{res[0]}] = {source};")
        elif op == "OP_OUTPUT":
            lines.append(f"    {outputs[res[0]]}[{res[1]}] = w[{args[0]}];")
        elif op in _UNARY:
            lines.append(f"    w[{res[0]}] = {_UNARY[op].format(f'w[{args[0]}]')};")
        elif op in _BINARY:
            lines.append(f"    w[{res[0]}] = {_BINARY[op].format(f'w[{args[0]}]', f'w[{args[1]}]')};")
        else:
            raise ConfigError("controller", "a controller whose expressions use operations C99's libm has "
                              f"(gainbench cannot write CasADi operation {fn.instruction_id(k)} as C)", name)
    lines.append("}")
    return "\n".join(lines)


@dataclass(frozen=True)
class ControllerTerms:
    """The numeric controller of one design, as CasADi functions with every constant folded in.

    ``reference``: t -> (q_d, q_d', q_d''); ``torque``: (q, q', q_d, q_d', q_d'') -> the commanded
    torque u (feedforward (9) on the nominal model plus the family's feedback), before clipping;
    ``torque_limits``: N m per joint, or None; ``saturates``: whether the design clips u to them.
    """

    n: int
    reference: ca.Function
    torque: ca.Function
    torque_limits: tuple[float, ...] | None
    saturates: bool


def controller_terms(loop, theta: np.ndarray) -> ControllerTerms:
    """The controller of ``loop`` (a ``sim.closed_loop.ClosedLoop``) at the gains ``theta``, on
    the scenario's nominal payload: the very expressions the simulator compiles.

    Parameters
    ----------
    loop : sim.closed_loop.ClosedLoop
        The design's closed loop.
    theta : numpy.ndarray
        The family's parameters.

    Returns
    -------
    ControllerTerms
        Its reference and torque functions.
    """
    n, scenario = loop.n, loop.scenario
    q, v, q_d, v_d, a_d = (ca.SX.sym(name, n) for name in ("q", "v", "q_d", "v_d", "a_d"))
    p = loop.parameters(theta, scenario.payload, scenario.payload_nominal)
    u, _ = loop.tracking_controller(q, v, ca.vertcat(q_d, v_d, a_d), ca.DM(p))
    torque = ca.Function("gb_torque_terms", [q, v, q_d, v_d, a_d], [u], ["q", "v", "q_d", "v_d", "a_d"], ["u"])
    t = ca.SX.sym("t")
    reference = ca.Function("gb_reference_terms", [t], list(loop.trajectory.function(t)), ["t"],
                            ["q_d", "v_d", "a_d"])
    limits = scenario.torque_limits
    return ControllerTerms(n, reference, torque, None if limits is None else tuple(float(x) for x in limits),
                           bool(scenario.saturate))


@dataclass(frozen=True)
class CSources:
    """The two files of an export: the header's and the source's text."""

    header: str
    source: str


def _comment(lines: list[str]) -> str:
    return "/*\n" + "\n".join(f" * {line}".rstrip() for line in lines) + "\n */"


def c_sources(terms: ControllerTerms, about: list[str], macros: dict[str, str]) -> CSources:
    """``gainbench_controller.h`` and ``.c`` for one design's controller.

    Parameters
    ----------
    terms : ControllerTerms
        The controller (``controller_terms``).
    about : list of str
        Comment lines that open both files: the design, its hash, the gainbench version.
    macros : dict of str to str
        Extra ``#define`` lines of the header (name to C text), after ``GB_NUM_JOINTS``.

    Returns
    -------
    CSources
        The header and the source.
    """
    n = terms.n
    defines = [f"#define GB_NUM_JOINTS {n}", *(f"#define {k} {v}" for k, v in macros.items())]
    header = "\n".join([
        _comment([HEADER_NAME, *about]),
        "#ifndef GAINBENCH_CONTROLLER_H", "#define GAINBENCH_CONTROLLER_H", "", *defines, "",
        "#ifdef __cplusplus", 'extern "C" {', "#endif", "",
        "/* the design file's reference at time t (s); returns 0 */",
        "int gb_reference(double t, double q_d[], double v_d[], double a_d[]);", "",
        "/* the design's controller: feedforward (9) on the nominal model (nominal payload)",
        "   plus the family's feedback, clipped to the torque limits only when the design",
        "   saturates; returns 0, 1 if any torque was clipped, -1 if an input is not finite",
        "   (tau is then all zeros; also when the torque itself is not finite) */",
        "int gb_torque(const double q[], const double v[], const double q_d[],",
        "              const double v_d[], const double a_d[], double tau[]);", "",
        "#ifdef __cplusplus", "}", "#endif", "", "#endif /* GAINBENCH_CONTROLLER_H */", ""])
    vector = "const double {}[]"
    reference = c_function(terms.reference, "gb_reference_terms", ["double t"], ["q_d", "v_d", "a_d"])
    torque = c_function(terms.torque, "gb_torque_terms", [vector.format(x) for x in ("q", "v", "q_d", "v_d", "a_d")],
                        ["u"])
    clip = terms.saturates and terms.torque_limits is not None
    parts = [
        _comment([SOURCE_NAME, *about, "",
                  "C99, needs only libm: no allocation, no writable globals, re-entrant (every number",
                  "lives on the caller's stack). Written by gainbench from the expressions its simulator",
                  "compiles: do not edit, export again from the design file."]),
        "#include <math.h>", f'#include "{HEADER_NAME}"', "",
    ]
    if clip:
        limits = ", ".join(c_number(x) for x in terms.torque_limits)
        parts += [f"static const double gb_torque_limits[GB_NUM_JOINTS] = {{{limits}}}; /* N m */", ""]
    parts += [reference, "", torque, "",
              "int gb_reference(double t, double q_d[], double v_d[], double a_d[])", "{",
              "    gb_reference_terms(t, q_d, v_d, a_d);", "    return 0;", "}", "",
              "static int gb_all_finite(const double x[])", "{", "    int i;",
              "    for (i = 0; i < GB_NUM_JOINTS; ++i) {", "        if (!isfinite(x[i])) {", "            return 0;",
              "        }", "    }", "    return 1;", "}", "",
              "static int gb_rejected(double tau[])", "{", "    int i;",
              "    for (i = 0; i < GB_NUM_JOINTS; ++i) {", "        tau[i] = 0.0;", "    }", "    return -1;", "}", "",
              "int gb_torque(const double q[], const double v[], const double q_d[],",
              "              const double v_d[], const double a_d[], double tau[])", "{",
              "    double u[GB_NUM_JOINTS]; /* the torque is computed here: tau may alias an input */",
              "    int i, status = 0;",
              "    if (!(gb_all_finite(q) && gb_all_finite(v) && gb_all_finite(q_d) && gb_all_finite(v_d)",
              "          && gb_all_finite(a_d))) {", "        return gb_rejected(tau);", "    }",
              "    gb_torque_terms(q, v, q_d, v_d, a_d, u);",
              "    if (!gb_all_finite(u)) {", "        return gb_rejected(tau);", "    }",
              "    for (i = 0; i < GB_NUM_JOINTS; ++i) {"]
    if clip:
        parts += ["        if (u[i] > gb_torque_limits[i]) {", "            u[i] = gb_torque_limits[i];",
                  "            status = 1;", "        } else if (u[i] < -gb_torque_limits[i]) {",
                  "            u[i] = -gb_torque_limits[i];", "            status = 1;", "        }"]
    parts += ["        tau[i] = u[i];", "    }", "    return status;", "}", ""]
    return CSources(header, "\n".join(parts))
