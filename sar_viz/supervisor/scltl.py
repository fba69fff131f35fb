"""scLTL formulas -> minimal deterministic finite automata (paper Sec. IV-A, SPEC section 6).

Grammar (paper Def. IV.1, Belta et al. Def. 2.3)::

    f ::= true | o | !o | f & f | f | f | X f | f U f | F f | f -> f     (plus `false`, `( f )`)

Precedence, tightest first: unary `!` `X` `F` > `U` (right assoc) > `&` > `|` > `->` (right
assoc). So `F a & b U c -> d` reads `((F a) & (b U c)) -> d`.

Accepted spellings (ASCII first, then the paper's symbols and its LaTeX macros):

    eventually  F   ◇ (U+25C7)  ♢ (U+2662)  ⋄ (U+22C4)  ◊ (U+25CA)  \\eventually \\Diamond
    next        X   ○ (U+25CB)  ◯ (U+25EF)  \\lnext \\next \\bigcirc \\circ
    until       U   𝒰 (U+1D4B0)  \\until
    and         &  &&  ∧   \\land \\wedge          or   |  ||  ∨   \\lor \\vee
    not         !  ~   ¬   \\lnot \\neg            implies   ->  =>  →  ⇒  \\rightarrow \\to
    true        true  ⊤  \\true \\top              false     false  ⊥  \\false \\bot

Atoms are identifiers `[a-z_][a-z0-9_]*`. An operator letter must not run into an identifier
(`Xa` is an error, write `X a` or `X(a)`), as in flloat. `G` / `□` (always), `R` (release) and
`W` (weak until) are rejected: they are not co-safe.

Negations are pushed to the atoms (negation normal form). A negation that reaches `X`, `F` or
`U`, or an implication whose left side is temporal, leaves the co-safe fragment and is rejected.
Every error is a `ScltlError` (a `ValueError`) carrying the 0-based column of the culprit.

Semantics are LTLf with strong next (flloat's `truth()`): a finite non-empty trace `l0 .. ln-1`
of letters (sets of true atoms) satisfies `X f` at position i only if i + 1 < n. The automaton is
built by formula progression (derivatives): a state is the obligation the rest of the trace
must meet, kept as a disjunctive normal form over temporal "leaves" with absorption, so the state
set is finite and conjunctions of eventualities stay small (`F a & F b & F c & F d` has the 16
states "which ones are still missing"). A state accepts when its obligation is met by the empty
rest of the trace, which for this fragment happens exactly when the obligation simplified to
"done"; since the fragment is extension-closed, that state is absorbing. The explored automaton
is then minimized (Moore partition refinement), which also merges every dead state into one sink.
"""

from __future__ import annotations

import functools
import itertools
import threading
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

__all__ = ["Automaton", "ScltlError", "compile_scltl", "parse_scltl"]

MAX_ATOMS = 12
"""Letters are all subsets of the atoms; beyond this the alphabet is too large to enumerate."""
MAX_FORMULA_CHARS = 1000
"""Longest formula text accepted. The paper's specifications have ~80 characters; a mission
spec a person can still read fits in a few hundred."""
MAX_DEPTH = 64
"""Deepest nesting of operators (`F(F(a))` is 2 levels; a chain `a & b & c` is one). The
parser and the passes after it recurse once per level (the parser six frames per bracket), so
this keeps them well below Python's recursion limit: 5000 nested `F(` is a `ScltlError`, never
a RecursionError. The paper's formulas are 6 levels deep."""
MAX_STATES = 2000
"""Bound on explored (pre-minimization) states, so a pathological formula fails loudly and
quickly (the allocator searches the automaton every step; the paper's have 3 and 4 states)."""
MAX_WORK = 1_000_000
"""Bound on the clause operations of one `compile_scltl` (pairs a conjunction of obligations
forms, subset tests of absorption), counted as if every cache were cold, so the verdict never
depends on what was compiled before: about 2-3 s on the project's 2-core machine (~10 s when
it is heavily shared). Formula progression is exponential in the worst case: random 500-800
character formulas explored for 10 s to 160 s with only the state bound, and
`F(a & X X X b) & ...` (4^k alternatives per state) for hours. The paper's specifications cost
under 2000 units, an automaton of 729 states ~600 000."""


class ScltlError(ValueError):
    """A formula outside the scLTL fragment, or malformed; `position` is the 0-based column."""

    def __init__(self, position: int, reason: str):
        super().__init__(f"col {position}: {reason}")
        self.position = position
        self.reason = reason


# --------------------------------------------------------------------------------------------
# Formulas in negation normal form (hashable, normalized by the mk_* constructors)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Const:
    """`true` (holds at any existing position) or `false`."""

    value: bool


@dataclass(frozen=True)
class Lit:
    """An atom (`positive`) or its negation."""

    name: str
    positive: bool = True


@dataclass(frozen=True)
class And:
    args: tuple[Formula, ...]


@dataclass(frozen=True)
class Or:
    args: tuple[Formula, ...]


@dataclass(frozen=True)
class Next:
    arg: Formula


@dataclass(frozen=True)
class Eventually:
    arg: Formula


@dataclass(frozen=True)
class Until:
    left: Formula
    right: Formula


Formula = Const | Lit | And | Or | Next | Eventually | Until
TRUE = Const(True)
FALSE = Const(False)

# Binding strength used by the printer (higher binds tighter); mirrors the parser.
_PREC_OR, _PREC_AND, _PREC_UNTIL, _PREC_UNARY = 1, 2, 3, 4


def _prec(f: Formula) -> int:
    if isinstance(f, Or):
        return _PREC_OR
    if isinstance(f, And):
        return _PREC_AND
    if isinstance(f, Until):
        return _PREC_UNTIL
    return _PREC_UNARY


@functools.cache
def to_text(f: Formula) -> str:
    """ASCII text of a formula that `parse_scltl` reads back to the same formula."""
    if isinstance(f, Const):
        return "true" if f.value else "false"
    if isinstance(f, Lit):
        return f.name if f.positive else "!" + f.name
    if isinstance(f, Next | Eventually):
        op = "X" if isinstance(f, Next) else "F"
        inner = to_text(f.arg)
        return f"{op} {inner}" if _prec(f.arg) == _PREC_UNARY else f"{op}({inner})"
    if isinstance(f, Until):
        left = to_text(f.left)
        right = to_text(f.right)
        if _prec(f.left) <= _PREC_UNTIL:  # U is right-associative: a left U needs brackets
            left = f"({left})"
        if _prec(f.right) < _PREC_UNTIL:
            right = f"({right})"
        return f"{left} U {right}"
    # And / Or: bracket anything looser, and (for readability) a conjunction inside a disjunction.
    sep = " & " if isinstance(f, And) else " | "
    parts = []
    for a in f.args:
        s = to_text(a)
        parts.append(f"({s})" if _prec(a) <= _PREC_AND else s)
    return sep.join(parts)


_RANK = {Const: 0, Lit: 1, Next: 2, Eventually: 3, Until: 4, And: 5, Or: 6}


def _key(f: Formula) -> tuple[int, str, str]:
    """Canonical order of &/| arguments: literals by atom name first, temporal formulas after."""
    text = to_text(f)
    return (_RANK[type(f)], text.lstrip("!"), text)


def mk_and(args: Iterable[Formula]) -> Formula:
    """Flattened, sorted, deduplicated conjunction; `true` is neutral, `false` absorbing.

    `true & f == f` also where no position is left, because every non-constant formula is false
    there too; `p & !p` (same position) is `false`.
    """
    flat: set[Formula] = set()
    for a in args:
        for b in a.args if isinstance(a, And) else (a,):
            if b == FALSE:
                return FALSE
            if b != TRUE:
                flat.add(b)
    for b in flat:
        if isinstance(b, Lit) and Lit(b.name, not b.positive) in flat:
            return FALSE
    if not flat:
        return TRUE
    if len(flat) == 1:
        return next(iter(flat))
    return And(tuple(sorted(flat, key=_key)))


def mk_or(args: Iterable[Formula]) -> Formula:
    """Flattened, sorted, deduplicated disjunction; `false` is neutral, `true` absorbing."""
    flat: set[Formula] = set()
    for a in args:
        for b in a.args if isinstance(a, Or) else (a,):
            if b == TRUE:
                return TRUE
            if b != FALSE:
                flat.add(b)
    for b in flat:
        if isinstance(b, Lit) and Lit(b.name, not b.positive) in flat:
            return TRUE  # p | !p holds at any existing position, and both are false past the end
    if not flat:
        return FALSE
    if len(flat) == 1:
        return next(iter(flat))
    return Or(tuple(sorted(flat, key=_key)))


def mk_next(f: Formula) -> Formula:
    return FALSE if f == FALSE else Next(f)


def mk_eventually(f: Formula) -> Formula:
    if isinstance(f, Const | Eventually):  # F true = true, F false = false, F F g = F g
        return f
    return Eventually(f)


def mk_until(left: Formula, right: Formula) -> Formula:
    if isinstance(right, Const):  # f U true = true, f U false = false
        return right
    if left == FALSE:
        return right
    if left == TRUE:
        return mk_eventually(right)  # F g is true U g (paper Def. IV.1)
    return Until(left, right)


def atoms_of(f: Formula) -> frozenset[str]:
    if isinstance(f, Lit):
        return frozenset((f.name,))
    if isinstance(f, Const):
        return frozenset()
    if isinstance(f, And | Or):
        return frozenset().union(*(atoms_of(a) for a in f.args))
    if isinstance(f, Until):
        return atoms_of(f.left) | atoms_of(f.right)
    return atoms_of(f.arg)


# --------------------------------------------------------------------------------------------
# Lexer and parser
# --------------------------------------------------------------------------------------------

_SYMBOLS: dict[str, str] = {
    "&&": "&", "&": "&", "∧": "&",
    "||": "|", "|": "|", "∨": "|",
    "!": "!", "~": "!", "¬": "!",
    "->": "->", "=>": "->", "→": "->", "⇒": "->",
    "(": "(", ")": ")",
    "◇": "F", "♢": "F", "⋄": "F", "◊": "F",
    "○": "X", "◯": "X",
    "𝒰": "U",
    "⊤": "true", "⊥": "false",
    "□": "G", "◻": "G", "◽": "G",
}  # fmt: skip
_LATEX: dict[str, str] = {
    "eventually": "F", "diamond": "F", "Diamond": "F", "lozenge": "F",
    "lnext": "X", "next": "X", "bigcirc": "X", "circ": "X",
    "until": "U",
    "land": "&", "wedge": "&", "lor": "|", "vee": "|", "lnot": "!", "neg": "!",
    "rightarrow": "->", "to": "->", "implies": "->", "Rightarrow": "->",
    "true": "true", "top": "true", "false": "false", "bot": "false",
    "always": "G", "Box": "G", "square": "G",
}  # fmt: skip
_OPERATOR_LETTERS = {"F": "F", "X": "X", "U": "U", "G": "G", "R": "R", "W": "W"}
_NOT_CO_SAFE = {
    "G": "'G' (always) is not co-safe",
    "R": "'R' (release) is not co-safe",
    "W": "'W' (weak until) is not co-safe",
}
_OP_NAMES = {"X": "next", "F": "eventually", "U": "until"}


@dataclass(frozen=True)
class _Token:
    kind: str
    """`atom`, `true`, `false`, an operator (`& | ! -> X F U`), `(`, `)` or `end`."""
    pos: int
    text: str


def _is_ident_char(c: str) -> bool:
    return c == "_" or ("a" <= c <= "z") or ("0" <= c <= "9")


def _lex(text: str) -> list[_Token]:
    tokens: list[_Token] = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c.isspace():
            i += 1
            continue
        if c == "_" or "a" <= c <= "z":
            j = i
            while j < n and _is_ident_char(text[j]):
                j += 1
            word = text[i:j]
            kind = word if word in ("true", "false") else "atom"
            tokens.append(_Token(kind, i, word))
            i = j
            continue
        if c in _OPERATOR_LETTERS:
            if i + 1 < n and (_is_ident_char(text[i + 1]) or text[i + 1].isupper()):
                j = i
                while j < n and (text[j].isalnum() or text[j] == "_"):
                    j += 1
                raise ScltlError(
                    i,
                    f"unexpected {text[i:j]!r}: atoms start with a lowercase letter or '_', "
                    f"and an operator letter needs a space or '(' after it",
                )
            tokens.append(_Token(_OPERATOR_LETTERS[c], i, c))
            i += 1
            continue
        if c == "\\":
            j = i + 1
            while j < n and text[j].isalpha():
                j += 1
            name = text[i + 1 : j]
            if name not in _LATEX:
                raise ScltlError(i, f"unknown macro {text[i:j]!r}")
            tokens.append(_Token(_LATEX[name], i, text[i:j]))
            i = j
            continue
        for sym in (text[i : i + 2], c):
            if sym in _SYMBOLS:
                tokens.append(_Token(_SYMBOLS[sym], i, sym))
                i += len(sym)
                break
        else:
            raise ScltlError(i, f"unexpected character {c!r}")
    for t in tokens:
        if t.kind in _NOT_CO_SAFE:
            raise ScltlError(t.pos, _NOT_CO_SAFE[t.kind])
    tokens.append(_Token("end", n, ""))
    return tokens


# Parse tree: (kind, position, *children); atoms carry their name. The elements are
# heterogeneous (str kind, int position, then child nodes or an atom's name), so the alias leaves
# them open: the passes below read them by position, as the kind says.
_Node = tuple[Any, ...]


class _Parser:
    def __init__(self, text: str, known_atoms: frozenset[str] | None):
        self.tokens = _lex(text)
        self.i = 0
        self.known = known_atoms
        self.depth = 0
        """Current recursion depth of the rules that call themselves (brackets, unary
        operators, the right-associative `U` and `->`), bounded by 2 MAX_DEPTH: a bracket
        costs six Python frames, so the parser stays below ~800 of Python's 1000."""

    def _enter(self, pos: int) -> None:
        self.depth += 1
        if self.depth > 2 * MAX_DEPTH:
            raise ScltlError(pos, f"formula nested deeper than {MAX_DEPTH} levels")

    def peek(self) -> _Token:
        return self.tokens[self.i]

    def take(self) -> _Token:
        t = self.tokens[self.i]
        self.i += 1
        return t

    def parse(self) -> _Node:
        node = self.implication()
        t = self.peek()
        if t.kind != "end":
            what = "')' without a matching '('" if t.kind == ")" else f"{t.text!r}"
            raise ScltlError(t.pos, f"unexpected {what} after a complete formula")
        return node

    def implication(self) -> _Node:
        left = self.disjunction()
        if self.peek().kind == "->":
            t = self.take()
            self._enter(t.pos)
            right = self.implication()  # right-associative
            self.depth -= 1
            return ("->", t.pos, left, right)
        return left

    def disjunction(self) -> _Node:
        # A chain `a | b | c` is one n-ary node: its length is no nesting (see _check_depth).
        parts = [self.conjunction()]
        pos = self.peek().pos
        while self.peek().kind == "|":
            self.take()
            parts.append(self.conjunction())
        return parts[0] if len(parts) == 1 else ("|", pos, *parts)

    def conjunction(self) -> _Node:
        parts = [self.until()]
        pos = self.peek().pos
        while self.peek().kind == "&":
            self.take()
            parts.append(self.until())
        return parts[0] if len(parts) == 1 else ("&", pos, *parts)

    def until(self) -> _Node:
        left = self.unary()
        if self.peek().kind == "U":
            t = self.take()
            self._enter(t.pos)
            right = self.until()  # right-associative, as in flloat
            self.depth -= 1
            return ("U", t.pos, left, right)
        return left

    def unary(self) -> _Node:
        t = self.peek()
        if t.kind in ("!", "X", "F"):
            self.take()
            self._enter(t.pos)
            arg = self.unary()
            self.depth -= 1
            return (t.kind, t.pos, arg)
        return self.primary()

    def primary(self) -> _Node:
        t = self.take()
        if t.kind == "atom":
            if self.known is not None and t.text not in self.known:
                known = ", ".join(sorted(self.known))
                raise ScltlError(t.pos, f"unknown atom {t.text!r} (known: {known})")
            return ("atom", t.pos, t.text)
        if t.kind in ("true", "false"):
            return (t.kind, t.pos)
        if t.kind == "(":
            self._enter(t.pos)
            node = self.implication()
            self.depth -= 1
            close = self.take()
            if close.kind == "end":
                raise ScltlError(t.pos, "'(' is never closed")
            if close.kind != ")":
                raise ScltlError(close.pos, f"expected an operator or ')', found {close.text!r}")
            return node
        if t.kind == "end":
            raise ScltlError(t.pos, "formula ends where an operand is expected")
        raise ScltlError(t.pos, f"expected an atom, 'true' or '(', found {t.text!r}")


def _check_depth(root: tuple[object, ...]) -> None:
    """Refuse operators nested deeper than MAX_DEPTH, before the recursive passes below walk the
    tree. Atoms are no level: `F(F(a))` is 2. (The parser's own bound counts brackets too.)"""
    stack: list[tuple[tuple[object, ...], int]] = [(root, 0)]
    while stack:
        node, above = stack.pop()
        if node[0] in ("atom", "true", "false"):
            continue
        if above + 1 > MAX_DEPTH:
            pos = node[1]
            raise ScltlError(pos if isinstance(pos, int) else 0,
                             f"formula nested deeper than {MAX_DEPTH} levels")
        stack.extend((c, above + 1) for c in node[2:] if isinstance(c, tuple))


def _is_propositional(node: _Node) -> bool:
    if node[0] in ("X", "F", "U"):
        return False
    return all(_is_propositional(c) for c in node[2:] if isinstance(c, tuple))


def _nnf(node: _Node, negated: bool) -> Formula:
    """Push negations to the atoms; reject what leaves the co-safe fragment."""
    kind, pos = node[0], node[1]
    if kind == "atom":
        return Lit(node[2], not negated)
    if kind in ("true", "false"):
        return Const((kind == "true") != negated)
    if kind == "!":
        return _nnf(node[2], not negated)
    if kind in ("X", "F", "U"):
        if negated:
            raise ScltlError(
                pos, f"negated '{kind}' ({_OP_NAMES[kind]}) is not co-safe (negation reaches it)"
            )
        if kind == "X":
            return mk_next(_nnf(node[2], False))
        if kind == "F":
            return mk_eventually(_nnf(node[2], False))
        return mk_until(_nnf(node[2], False), _nnf(node[3], False))
    if kind == "->":
        if not _is_propositional(node[2]):
            raise ScltlError(pos, "the left side of '->' must be propositional (no X, F or U)")
        # a -> b is !a | b (paper Def. IV.1); its negation is a & !b.
        if negated:
            return mk_and((_nnf(node[2], False), _nnf(node[3], True)))
        return mk_or((_nnf(node[2], True), _nnf(node[3], False)))
    conj = (kind == "&") != negated  # De Morgan
    parts = [_nnf(child, negated) for child in node[2:]]
    return mk_and(parts) if conj else mk_or(parts)


def parse_scltl(text: str, known_atoms: Iterable[str] | None = None) -> Formula:
    """Parse `text` into a normalized negation-normal-form formula (raises `ScltlError`)."""
    known = None if known_atoms is None else frozenset(known_atoms)
    if not text.strip():
        raise ScltlError(0, "empty formula")
    if len(text) > MAX_FORMULA_CHARS:
        raise ScltlError(
            MAX_FORMULA_CHARS, f"formula of {len(text)} characters; at most {MAX_FORMULA_CHARS}"
        )
    tree = _Parser(text, known).parse()
    _check_depth(tree)
    return _nnf(tree, False)


# --------------------------------------------------------------------------------------------
# Progression on DNF obligations
# --------------------------------------------------------------------------------------------
# An obligation is a frozenset of clauses (a disjunction), a clause a frozenset of leaves (a
# conjunction); leaves are formulas to be met from the next position on: literals, `true`
# ("one more letter"), X, F and U formulas. DONE = {{}} is met by anything, even by no further
# letter; DEAD = {} by nothing.

Clause = frozenset[Formula]
Obligation = frozenset[Clause]
DONE: Obligation = frozenset((frozenset(),))
DEAD: Obligation = frozenset()
_NONEMPTY = frozenset((TRUE,))


def _clause(leaves: Iterable[Formula]) -> Clause | None:
    c = frozenset(leaves)
    for leaf in c:
        if isinstance(leaf, Lit) and Lit(leaf.name, not leaf.positive) in c:
            return None  # p and !p at the same position
    if TRUE in c and len(c) > 1:
        c = c - {TRUE}  # any other leaf already needs a position
    return c


class _Work(threading.local):
    """Work accounting of this thread (per thread: the app may load a scenario while its tick
    thread builds a mission)."""

    left: int | None = None
    """Units the running `compile_scltl` may still spend (None outside one)."""
    spent: int = 0
    """Units spent so far by this thread: a cached call's cost is the difference."""


_work = _Work()


def _spend(units: int) -> None:
    _work.spent += units
    if _work.left is None:
        return
    _work.left -= units
    if _work.left < 0:
        raise _too_complex()


def _too_complex() -> ScltlError:
    return ScltlError(
        0,
        f"formula too complex: building its automaton needs more than {MAX_WORK} clause "
        "operations (conjunctions of eventualities, X chains and U multiply the states' "
        "alternatives); split or simplify it",
    )


_R = TypeVar("_R")


def _charged(fn: Callable[..., _R]) -> Callable[..., _R]:
    """Like functools.cache, but each hit is charged what the result cost to compute, so a
    compile spends the same work however warm the caches are: a formula `check` accepted in a
    fresh process is accepted by the mission later, and one it refused is refused again."""
    cache: dict[tuple[object, ...], tuple[_R, int]] = {}

    @functools.wraps(fn)
    def wrapper(*args: object) -> _R:
        hit = cache.get(args)
        if hit is None:
            before = _work.spent
            value = fn(*args)
            hit = (value, _work.spent - before)
            cache[args] = hit
        else:
            _spend(hit[1])
        return hit[0]

    return wrapper


def _absorb(clauses: Iterable[Clause]) -> Obligation:
    cs = set(clauses)
    if frozenset() in cs:
        return DONE
    if _NONEMPTY in cs:
        return frozenset((_NONEMPTY,))  # every other clause implies "one more letter"
    _spend(len(cs))
    # Charged len(cs) x (kept clauses), which does not depend on the order of the set (the
    # kept ones are the minimal clauses): refusing as soon as it cannot fit is the same test.
    room = _work.left
    kept: list[Clause] = []
    for c in sorted(cs, key=len):
        if not any(k <= c for k in kept):
            kept.append(c)
            if room is not None and len(cs) * len(kept) > room:
                raise _too_complex()
    _spend(len(cs) * len(kept))
    return frozenset(kept)


def _or(*obs: Obligation) -> Obligation:
    return _absorb(itertools.chain.from_iterable(obs))


def _and(a: Obligation, b: Obligation) -> Obligation:
    _spend(len(a) * len(b))
    out = []
    for ca in a:
        for cb in b:
            c = _clause(ca | cb)
            if c is not None:
                out.append(c)
    return _absorb(out)


@_charged
def _dnf(f: Formula) -> Obligation:
    """Obligation "f holds at the next position"."""
    if f == FALSE:
        return DEAD
    if isinstance(f, And):
        out = DONE
        for a in f.args:
            out = _and(out, _dnf(a))
        return out
    if isinstance(f, Or):
        return _or(*(_dnf(a) for a in f.args))
    return frozenset((frozenset((f,)),))


@_charged
def _progress(f: Formula, letter: frozenset[str]) -> Obligation:
    """What remains of "f holds here" after reading `letter` here (formula progression)."""
    if isinstance(f, Const):
        return DONE if f.value else DEAD
    if isinstance(f, Lit):
        return DONE if (f.name in letter) == f.positive else DEAD
    if isinstance(f, And):
        out = DONE
        for a in f.args:
            out = _and(out, _progress(a, letter))
            if not out:
                break
        return out
    if isinstance(f, Or):
        return _or(*(_progress(a, letter) for a in f.args))
    if isinstance(f, Next):
        return _dnf(f.arg)  # strong next: the argument is owed at the next position
    if isinstance(f, Eventually):
        return _or(_progress(f.arg, letter), _dnf(f))
    # f U g = g | (f & X(f U g))
    return _or(_progress(f.right, letter), _and(_progress(f.left, letter), _dnf(f)))


def _ordered(ob: Iterable[Iterable[Formula]]) -> list[list[Formula]]:
    """The clauses and leaves of an obligation in a fixed order (sets iterate in an order that
    varies with Python's hash seed; progression stops early at a dead clause, so its work, and
    with it the work bound's verdict, must not)."""
    clauses = [sorted(c, key=_key) for c in ob]
    return sorted(clauses, key=lambda leaves: [_key(leaf) for leaf in leaves])


def _progress_obligation(ob: list[list[Formula]], letter: frozenset[str]) -> Obligation:
    out: list[Obligation] = []
    for clause in ob:
        acc = DONE
        for leaf in clause:
            acc = _and(acc, _progress(leaf, letter))
            if not acc:
                break
        out.append(acc)
    return _or(*out)


def _obligation_formula(ob: Obligation) -> Formula:
    if ob == DONE:
        return TRUE
    return mk_or(mk_and(c) for c in ob)


# --------------------------------------------------------------------------------------------
# Automaton
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Automaton:
    """Minimal complete DFA of an scLTL formula over all letters of its atoms.

    Letters are sets of true atoms; `transitions[s][m]` is the successor of state `s` on the
    letter whose bit i is set when `atoms[i]` is true. States are numbered in breadth-first
    order from the initial state 0.
    """

    formula: str
    """The formula in negation normal form (ASCII)."""
    atoms: tuple[str, ...]
    """Atoms of the formula, sorted; other atoms in a letter are ignored."""
    states: tuple[int, ...]
    initial: int
    accepting: frozenset[int]
    """Accepting states; each is absorbing (there is one, unless the formula is unsatisfiable)."""
    sink: int | None
    """The rejecting trap state, if any."""
    transitions: tuple[tuple[int, ...], ...]
    residuals: tuple[str, ...]
    """Per state, the obligation on the rest of the trace (formula text)."""
    _distance: tuple[int | None, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Backward BFS from the accepting states over all letters.
        preds: list[set[int]] = [set() for _ in self.states]
        for s, row in enumerate(self.transitions):
            for t in row:
                preds[t].add(s)
        dist: list[int | None] = [None] * len(self.states)
        queue = deque(sorted(self.accepting))
        for s in queue:
            dist[s] = 0
        while queue:
            t = queue.popleft()
            for s in sorted(preds[t]):
                if dist[s] is None:
                    dist[s] = dist[t] + 1  # type: ignore[operator]
                    queue.append(s)
        object.__setattr__(self, "_distance", tuple(dist))

    def letter_index(self, letter: Iterable[str] | Mapping[str, bool]) -> int:
        """Bit mask of a letter; a mapping is read as {atom: truth value}."""
        if isinstance(letter, str):
            raise TypeError(f"a letter is a set of atoms, not the string {letter!r}")
        if isinstance(letter, Mapping):
            letter = [a for a, v in letter.items() if v]
        true = set(letter)
        return sum(1 << i for i, a in enumerate(self.atoms) if a in true)

    def step(self, state: int, letter: Iterable[str] | Mapping[str, bool]) -> int:
        return self.transitions[state][self.letter_index(letter)]

    def accepts(self, trace: Iterable[Iterable[str] | Mapping[str, bool]]) -> bool:
        """Whether the finite trace satisfies the formula (the empty trace: initial accepting)."""
        s = self.initial
        for letter in trace:
            s = self.step(s, letter)
        return s in self.accepting

    def distance_to_accept(self, state: int) -> int | None:
        """Fewest letters from `state` to an accepting state; None if none is reachable."""
        return self._distance[state]

    def describe(self, state: int) -> str:
        """What the state still waits for, as a formula over the rest of the trace."""
        if state in self.accepting:
            return "true (satisfied)"
        if state == self.sink:
            return "false (can no longer be satisfied)"
        return self.residuals[state]

    def guards(self, state: int) -> tuple[tuple[str, int], ...]:
        """Outgoing transitions grouped by successor: (guard text, successor), by successor."""
        by_target: dict[int, list[int]] = {}
        for m, t in enumerate(self.transitions[state]):
            by_target.setdefault(t, []).append(m)
        return tuple((_guard_text(ms, self.atoms), t) for t, ms in sorted(by_target.items()))

    def render(self) -> str:
        """Readable table of the automaton: one block per state, guards as Boolean formulas."""
        lines = [
            f"automaton of {self.formula}",
            f"atoms: {', '.join(self.atoms) or '(none)'}; {len(self.states)} states; "
            f"initial {self.initial}; accepting {sorted(self.accepting)}; sink {self.sink}",
        ]
        for s in self.states:
            tags = []
            if s == self.initial:
                tags.append("initial")
            if s in self.accepting:
                tags.append("accepting")
            if s == self.sink:
                tags.append("sink")
            tag = f" ({', '.join(tags)})" if tags else ""
            lines.append(f"state {s}{tag}: {self.describe(s)}")
            for guard, t in self.guards(s):
                lines.append(f"    {guard} -> {t}")
        return "\n".join(lines)


def _guard_text(minterms: Sequence[int], atoms: tuple[str, ...]) -> str:
    """Small DNF of a set of letters (Quine-McCluskey primes, then a greedy cover)."""
    k = len(atoms)
    full = (1 << k) - 1
    if len(minterms) == 1 << k:
        return "true"
    # An implicant is (values, care): letters m with m & care == values.
    level = {(m, full) for m in minterms}
    primes: set[tuple[int, int]] = set()
    while level:
        merged: set[tuple[int, int]] = set()
        used: set[tuple[int, int]] = set()
        items = sorted(level)
        for i, (v1, c1) in enumerate(items):
            for v2, c2 in items[i + 1 :]:
                diff = v1 ^ v2
                if c1 == c2 and diff & (diff - 1) == 0 and diff:
                    merged.add((v1 & ~diff, c1 & ~diff))
                    used.update(((v1, c1), (v2, c2)))
        primes |= level - used
        level = merged
    uncovered = set(minterms)
    cover: list[tuple[int, int]] = []
    while uncovered:
        best = max(
            sorted(primes),
            key=lambda p: (sum(1 for m in uncovered if m & p[1] == p[0]), -bin(p[1]).count("1")),
        )
        cover.append(best)
        uncovered = {m for m in uncovered if m & best[1] != best[0]}

    def cube(v: int, c: int) -> str:
        lits = [a if v >> i & 1 else "!" + a for i, a in enumerate(atoms) if c >> i & 1]
        return " & ".join(lits) if lits else "true"

    texts = sorted(cube(v, c) for v, c in cover)
    if len(texts) == 1:
        return texts[0]
    return " | ".join(f"({t})" if " & " in t else t for t in texts)


def _minimize(trans: list[list[int]], accepting: list[bool]) -> list[int]:
    """Moore partition refinement: block id of every state (complete DFA)."""
    block = [1 if a else 0 for a in accepting]
    n_blocks = len(set(block))
    while True:
        sigs: dict[tuple[int, tuple[int, ...]], int] = {}
        new = []
        for s, row in enumerate(trans):
            sig = (block[s], tuple(block[t] for t in row))
            new.append(sigs.setdefault(sig, len(sigs)))
        if len(sigs) == n_blocks:
            return new
        block, n_blocks = new, len(sigs)


def compile_scltl(text: str, known_atoms: Iterable[str] | None = None) -> Automaton:
    """Parse an scLTL formula and build its minimal DFA (raises `ScltlError`).

    Bounded: at most MAX_FORMULA_CHARS characters, MAX_DEPTH levels of nesting, MAX_STATES
    explored states and MAX_WORK clause operations; beyond any of them, a `ScltlError` says
    which (in a few seconds at most, never a RecursionError).
    """
    formula = parse_scltl(text, known_atoms)
    _work.left = MAX_WORK
    try:
        return _build(formula)
    finally:
        _work.left = None


def _build(formula: Formula) -> Automaton:
    atoms = tuple(sorted(atoms_of(formula)))
    if len(atoms) > MAX_ATOMS:
        raise ScltlError(0, f"{len(atoms)} atoms; at most {MAX_ATOMS} are supported")
    letters = [
        frozenset(a for i, a in enumerate(atoms) if m >> i & 1) for m in range(1 << len(atoms))
    ]

    # Explore obligations reachable from "formula holds at the first position".
    start = _dnf(formula)
    index: dict[Obligation, int] = {start: 0}
    obligations: list[Obligation] = [start]
    trans: list[list[int]] = []
    i = 0
    while i < len(obligations):
        row = []
        ordered = _ordered(obligations[i])
        for letter in letters:
            nxt = _progress_obligation(ordered, letter)
            if nxt not in index:
                if len(obligations) >= MAX_STATES:
                    raise ScltlError(0, f"automaton exceeds {MAX_STATES} states before minimizing")
                index[nxt] = len(obligations)
                obligations.append(nxt)
            row.append(index[nxt])
        trans.append(row)
        i += 1
    accepting = [ob == DONE for ob in obligations]

    # Minimize, then renumber blocks breadth-first from the initial state.
    block = _minimize(trans, accepting)
    rep: dict[int, int] = {}
    for s in range(len(obligations)):
        rep.setdefault(block[s], s)  # first-explored member names the block
    order: dict[int, int] = {block[0]: 0}
    queue = deque([block[0]])
    while queue:
        b = queue.popleft()
        for t in trans[rep[b]]:
            if block[t] not in order:
                order[block[t]] = len(order)
                queue.append(block[t])
    n = len(order)
    by_new = sorted(order, key=order.__getitem__)
    new_trans = tuple(tuple(order[block[t]] for t in trans[rep[b]]) for b in by_new)
    new_accepting = frozenset(order[b] for b in by_new if accepting[rep[b]])
    residuals = tuple(to_text(_obligation_formula(obligations[rep[b]])) for b in by_new)
    sink = None
    for s in range(n):
        if s not in new_accepting and all(t == s for t in new_trans[s]):
            sink = s  # minimal: at most one non-accepting trap
    return Automaton(
        formula=to_text(formula),
        atoms=atoms,
        states=tuple(range(n)),
        initial=0,
        accepting=new_accepting,
        sink=sink,
        transitions=new_trans,
        residuals=residuals,
    )
