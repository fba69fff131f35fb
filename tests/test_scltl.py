"""scLTL -> DFA: acceptance against flloat's LTLf truth(), the paper's specs, errors, minimality."""

from __future__ import annotations

import itertools
import os
import random
import re

import pytest
from flloat.parser.ltlf import LTLfParser

from sar_viz.config import DEFAULT_FORMULAS, ENVIRONMENT_OBSERVATIONS, ROBOT_OBSERVATIONS
from sar_viz.supervisor.scltl import Automaton, ScltlError, compile_scltl, parse_scltl, to_text

FLLOAT = LTLfParser()
ATOM_POOL = ("a", "b", "c", "d")
KNOWN = ROBOT_OBSERVATIONS + ENVIRONMENT_OBSERVATIONS


# ---------------------------------------------------------------- random formulas (seeded)


def random_prop(rng: random.Random, depth: int, atoms: tuple[str, ...]) -> str:
    """A propositional formula, negations anywhere (they must be pushed inward)."""
    if depth == 0 or rng.random() < 0.4:
        a = rng.choice(atoms)
        return a if rng.random() < 0.6 else f"!{a}"
    op = rng.choice(["&", "|", "!"])
    if op == "!":
        return f"!({random_prop(rng, depth - 1, atoms)})"
    return f"({random_prop(rng, depth - 1, atoms)} {op} {random_prop(rng, depth - 1, atoms)})"


def random_formula(rng: random.Random, depth: int, atoms: tuple[str, ...]) -> str:
    """A co-safe formula in the syntax both our parser and flloat's LTLf parser read."""
    if depth == 0 or rng.random() < 0.2:
        r = rng.random()
        if r < 0.05:
            return "true"
        a = rng.choice(atoms)
        return a if r < 0.7 else f"!{a}"
    op = rng.choice(["&", "|", "X", "F", "U", "U", "->", "prop"])
    if op in ("X", "F"):
        return f"{op}({random_formula(rng, depth - 1, atoms)})"
    if op == "->":
        return f"({random_prop(rng, 2, atoms)} -> {random_formula(rng, depth - 1, atoms)})"
    if op == "prop":
        return random_prop(rng, depth, atoms)
    left = random_formula(rng, depth - 1, atoms)
    return f"({left} {op} {random_formula(rng, depth - 1, atoms)})"


def formula_atoms(text: str) -> tuple[str, ...]:
    return tuple(sorted(set(re.findall(r"\b[a-z]\b", text))))


def letters_over(atoms: tuple[str, ...]) -> list[dict[str, bool]]:
    return [{a: bool(m >> i & 1) for i, a in enumerate(atoms)} for m in range(1 << len(atoms))]


def all_traces(atoms: tuple[str, ...], max_len: int):
    letters = letters_over(atoms)
    for n in range(1, max_len + 1):
        yield from itertools.product(letters, repeat=n)


def check_against_flloat(text: str, traces) -> int:
    ours = compile_scltl(text)
    ref = FLLOAT(text)
    n = 0
    for trace in traces:
        trace = list(trace)
        assert ours.accepts(trace) == ref.truth(trace), (text, trace)
        n += 1
    return n


def random_cases(seed: int, count: int, n_atoms: int, max_depth: int) -> list[str]:
    rng = random.Random(seed)
    out = []
    while len(out) < count:
        atoms = tuple(rng.sample(ATOM_POOL, n_atoms))
        text = random_formula(rng, rng.randint(1, max_depth), atoms)
        if len(formula_atoms(text)) == n_atoms:
            out.append(text)
    return out


# Every non-empty trace up to length 5 where that is cheap (<= 2 atoms: 1364 traces); with 3 and
# 4 atoms every trace up to length 4 / 3 plus seeded random traces of length 4-5. The full
# length-5 enumeration for every case runs with SAR_VIZ_EXHAUSTIVE=1 (~1.2M traces a 4-atom
# formula; about 14 min on 2 shared cores).
@pytest.mark.parametrize(
    "n_atoms,count,full_len", [(1, 40, 5), (2, 120, 5), (3, 25, 4), (4, 15, 3)]
)
def test_random_formulas_match_flloat(n_atoms: int, count: int, full_len: int) -> None:
    rng = random.Random(1000 + n_atoms)
    for text in random_cases(n_atoms, count, n_atoms, max_depth=4):
        atoms = formula_atoms(text)
        check_against_flloat(text, all_traces(atoms, full_len))
        if full_len < 5:
            letters = letters_over(atoms)
            sample = [
                [rng.choice(letters) for _ in range(rng.randint(full_len + 1, 5))]
                for _ in range(300)
            ]
            check_against_flloat(text, sample)


@pytest.mark.skipif(not os.environ.get("SAR_VIZ_EXHAUSTIVE"), reason="set SAR_VIZ_EXHAUSTIVE=1")
@pytest.mark.parametrize("n_atoms,count", [(3, 25), (4, 15)])
def test_random_formulas_match_flloat_exhaustive(n_atoms: int, count: int) -> None:
    for text in random_cases(n_atoms, count, n_atoms, max_depth=4):
        check_against_flloat(text, all_traces(formula_atoms(text), 5))


def test_distance_to_accept_is_shortest_accepted_trace() -> None:
    """BFS distance of the initial state = length of flloat's shortest satisfying trace."""
    for text in random_cases(7, 60, 2, max_depth=4):
        ours = compile_scltl(text)
        ref = FLLOAT(text)
        shortest = next(
            (len(t) for t in all_traces(formula_atoms(text), 5) if ref.truth(list(t))), None
        )
        d = ours.distance_to_accept(ours.initial)
        if shortest is not None:
            assert d == shortest, text
        else:
            assert d is None or d > 5, text


# ---------------------------------------------------------------- minimality (table filling)


def distinguishable_pairs(a: Automaton) -> set[tuple[int, int]]:
    """Myhill-Nerode table filling, independent of the Moore refinement used by the module."""
    n = len(a.states)
    marked = {
        (p, q) for p in range(n) for q in range(n) if (p in a.accepting) != (q in a.accepting)
    }
    changed = True
    while changed:
        changed = False
        for p in range(n):
            for q in range(n):
                if p != q and (p, q) not in marked:
                    row_p, row_q = a.transitions[p], a.transitions[q]
                    if any((row_p[m], row_q[m]) in marked for m in range(len(row_p))):
                        marked.add((p, q))
                        changed = True
    return marked


def assert_minimal_and_well_formed(a: Automaton) -> None:
    n = len(a.states)
    assert a.states == tuple(range(n)) and a.initial == 0
    assert all(len(row) == 1 << len(a.atoms) for row in a.transitions)
    # every pair of distinct states is distinguishable, so no smaller DFA exists
    marked = distinguishable_pairs(a)
    assert all((p, q) in marked for p in range(n) for q in range(n) if p != q)
    # every state reachable
    seen, stack = {0}, [0]
    while stack:
        for t in a.transitions[stack.pop()]:
            if t not in seen:
                seen.add(t)
                stack.append(t)
    assert seen == set(a.states)
    # accepting states absorbing (extension-closed fragment); at most one accepting, one sink
    assert len(a.accepting) <= 1
    for s in a.accepting:
        assert set(a.transitions[s]) == {s}
    if a.sink is not None:
        assert set(a.transitions[a.sink]) == {a.sink}
        assert a.distance_to_accept(a.sink) is None
    for s in a.states:
        if s != a.sink:
            assert a.distance_to_accept(s) is not None


@pytest.mark.parametrize("seed", range(4))
def test_random_automata_are_minimal(seed: int) -> None:
    for text in random_cases(seed, 30, 1 + seed % 3, max_depth=4):
        assert_minimal_and_well_formed(compile_scltl(text))


def test_conjunction_of_eventualities_stays_small() -> None:
    a = compile_scltl("F a & F b & F c & F d")
    assert len(a.states) == 16  # one state per subset of eventualities still missing
    assert_minimal_and_well_formed(a)
    six = compile_scltl("F a & F b & F c & F d & F e & F f")
    assert len(six.states) == 64
    assert six.accepts([{"a", "b"}, {"c"}, {"d", "e", "f"}])
    assert not six.accepts([{"a", "b"}, {"c"}, {"d", "e"}])


# ---------------------------------------------------------------- the paper's specifications


def test_paper_s1_hand_checked() -> None:
    a = compile_scltl(DEFAULT_FORMULAS["S1"], known_atoms=KNOWN)
    assert_minimal_and_well_formed(a)
    # waiting to find -> waiting for the quadrotor / for the bipeds -> done; no dead end
    assert len(a.states) == 4 and a.sink is None
    s0 = a.initial
    s_quad = a.step(s0, {"found"})
    s_biped = a.step(s0, {"found", "wind"})
    assert len({s0, s_quad, s_biped}) == 3
    assert a.step(s0, {"found", "wind", "untraversable"}) == s0
    assert a.step(s0, {"found", "untraversable"}) == s_quad  # no wind: quad can fly, terrain moot
    assert a.step(s_quad, {"found", "rescued_quad"}) in a.accepting
    assert a.step(s_quad, {"found", "rescued_biped"}) == s_quad
    assert a.step(s_quad, {"found", "wind"}) == s_biped  # wind appears: hand over to bipeds
    assert a.step(s_biped, {"found"}) == s_quad  # wind gone: back to the quadrotor
    assert a.step(s_biped, {"found", "wind", "untraversable"}) == s0  # nobody can go
    assert a.step(s_biped, {"found", "wind", "rescued_biped"}) in a.accepting
    assert [a.distance_to_accept(s) for s in (s0, s_quad, s_biped)] == [2, 1, 1]
    assert a.describe(s_quad).startswith("rescued_quad | F(")
    assert a.describe(s_biped).startswith("rescued_biped | F(")
    assert a.accepts([{"found"}, {"rescued_quad"}])
    assert a.accepts([{"found"}, {"found", "wind"}, {"rescued_biped"}])
    assert a.accepts([{}, {"found"}, {}, {"found"}, {"rescued_quad"}])
    assert not a.accepts([{"found", "wind"}, {"rescued_quad"}])
    assert not a.accepts([{"found", "wind", "untraversable"}, {"rescued_biped"}])
    assert not a.accepts([{"found"}])
    assert not a.accepts([])
    text = a.render()
    assert "found & !wind -> 1" in text and "rescued_quad -> 3" in text
    assert "state 0 (initial)" in text and "state 3 (accepting)" in text


def test_paper_s2_hand_checked() -> None:
    a = compile_scltl(DEFAULT_FORMULAS["S2"], known_atoms=KNOWN)
    assert_minimal_and_well_formed(a)
    assert len(a.states) == 3 and a.sink is None
    s1 = a.step(a.initial, {"found"})
    assert a.step(a.initial, {"found", "untraversable"}) == a.initial
    assert a.step(a.initial, {"found", "wind"}) == s1  # wind does not matter for S2
    assert a.step(s1, {"found", "rescued_quad"}) == s1  # a quadrotor cannot rescue S2
    assert a.step(s1, {"found", "rescued_biped"}) in a.accepting
    assert a.accepts([{"found"}, {"rescued_biped"}])
    assert not a.accepts([{"found"}, {"rescued_quad"}])
    assert not a.accepts([{"found", "untraversable"}, {"rescued_biped"}])


def test_paper_literal_formulas_in_unicode_accept_any_finding_trace() -> None:
    """The paper's S1 as printed (no outer F on the implications), in its own symbols: SPEC
    section 6's remark that it is satisfied as soon as the subject is found without wind."""
    paper_s1 = (
        "◇found ∧ (((found ∧ ¬wind) → ○rescued_quad) ∨ "
        "((found ∧ wind ∧ ¬untraversable) → ○rescued_biped))"
    )
    a = compile_scltl(paper_s1, known_atoms=KNOWN)
    ref = FLLOAT(
        "F found & (((found & !wind) -> X rescued_quad) | "
        "((found & wind & !untraversable) -> X rescued_biped))"
    )
    atoms = ("found", "rescued_biped", "rescued_quad", "untraversable", "wind")
    for trace in all_traces(atoms, 2):
        assert a.accepts(list(trace)) == ref.truth(list(trace))
    assert a.accepts([{"found"}])


# ---------------------------------------------------------------- syntax


@pytest.mark.parametrize(
    "text,same_as",
    [
        ("F a & b U c | d", "((F a) & (b U c)) | d"),
        ("a & !b -> c | X d", "(a & !b) -> (c | (X d))"),
        ("a U b U c", "a U (b U c)"),
        ("a -> b -> c", "a -> (b -> c)"),
        ("!a U X b", "(!a) U (X b)"),
        ("a | b & c", "a | (b & c)"),
        ("!(a & !b) | c", "!a | b | c"),
        ("a -> F b", "!a | F b"),
        ("!(a -> b)", "a & !b"),
        ("◇(a ∧ ○ b) ∨ ¬c 𝒰 d", "F(a & X b) | (!c U d)"),
        ("♢ a ∧ ◯ b ∨ ⊥", "F a & X b"),
        ("⊤ 𝒰 a", "F a"),
        (r"\eventually (a \land \lnext b) \lor \lnot c \until d", "F(a & X b) | (!c U d)"),
        ("a && b || ~c => X a", "!((a & b) | !c) | X a"),
        ("true U a", "F a"),
        ("_x1 & a", "a & _x1"),
    ],
)
def test_precedence_and_spellings(text: str, same_as: str) -> None:
    assert parse_scltl(text) == parse_scltl(same_as)


def test_printed_formula_parses_back() -> None:
    for text in random_cases(3, 200, 3, max_depth=5):
        f = parse_scltl(text)
        assert parse_scltl(to_text(f)) == f


@pytest.mark.parametrize(
    "text,col,reason",
    [
        ("found & G wind", 8, "'G' (always) is not co-safe"),
        ("□ found", 0, "not co-safe"),
        ("a R b", 2, "release"),
        ("!F found", 1, "negated 'F'"),
        ("found -> !(X rescued_quad)", 11, "negated 'X'"),
        ("!(a U b)", 4, "negated 'U'"),
        ("F found -> rescued_quad", 8, "left side of '->' must be propositional"),
        ("(X a) -> b", 6, "left side of '->' must be propositional"),
        ("found & fire", 8, "unknown atom 'fire'"),
        ("found &", 7, "ends where an operand is expected"),
        ("(found", 0, "never closed"),
        ("found)", 5, "without a matching '('"),
        ("Found", 0, "lowercase"),
        ("found # wind", 6, "unexpected character"),
        ("", 0, "empty"),
        (r"\always a", 0, "not co-safe"),
    ],
)
def test_errors_name_the_column_and_reason(text: str, col: int, reason: str) -> None:
    with pytest.raises(ScltlError) as info:
        compile_scltl(text, known_atoms=KNOWN + ("a", "b"))
    assert info.value.position == col
    assert reason in str(info.value)
    assert str(info.value).startswith(f"col {col}: ")
    assert isinstance(info.value, ValueError)


def test_negation_of_propositional_parts_is_fine() -> None:
    a = compile_scltl("!(found & wind) U rescued_quad", known_atoms=KNOWN)
    assert a.accepts([{"found"}, {"rescued_quad"}])
    assert not a.accepts([{"found", "wind"}, {"rescued_quad"}])


# ---------------------------------------------------------------- automaton API


def test_letters_true_and_trivial_formulas() -> None:
    a = compile_scltl("F found")
    assert a.step(a.initial, {"found", "not_an_atom"}) in a.accepting  # extra atoms ignored
    assert a.step(a.initial, {"found": False, "wind": True}) == a.initial  # mapping letters
    with pytest.raises(TypeError):
        a.step(a.initial, "found")
    t = compile_scltl("true")
    assert not t.accepts([]) and t.accepts([set()])  # as flloat: true needs a position
    x = compile_scltl("X true")
    assert not x.accepts([set()]) and x.accepts([set(), set()])
    f = compile_scltl("false | a & !a")
    assert f.sink == f.initial and not f.accepting and f.distance_to_accept(f.initial) is None
    assert "false" in f.describe(f.initial)


# ---------------------------------------------------------------------------- bounds


def _nested(op: str, n: int) -> str:
    return f"{op}(" * n + "found" + ")" * n


def test_nesting_is_bounded_without_recursion_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    from sar_viz.supervisor import scltl
    depth = scltl.MAX_DEPTH
    assert compile_scltl(_nested("F", depth)).accepts([{"found"}])  # at the bound: fine
    with pytest.raises(ScltlError, match=f"nested deeper than {depth} levels"):
        compile_scltl(_nested("F", depth + 1))
    # 5000 levels of every recursive construct: a ScltlError, never a RecursionError (the
    # length bound is lifted so that the nesting bound itself is what answers)
    monkeypatch.setattr(scltl, "MAX_FORMULA_CHARS", 10**6)
    for text in (
        _nested("F", 5000),
        _nested("X", 5000),
        "(" * 5000 + "found" + ")" * 5000,
        "X " * 5000 + "found",
        "!" * 5000 + "found",
        "found U " * 5000 + "found",
        "found -> " * 5000 + "found",
        _nested("F", 3000) + " & " + "X " * 3000 + "wind",
    ):
        with pytest.raises(ScltlError, match="nested deeper than"):
            parse_scltl(text)
    # a long flat chain is one level, not thousands
    chain = " & ".join(["found"] * 3000)
    assert parse_scltl(chain) == parse_scltl("found")


def test_formula_text_is_bounded() -> None:
    from sar_viz.supervisor import scltl
    limit = scltl.MAX_FORMULA_CHARS
    ok = "F found" + " " * (limit - len("F found"))
    assert len(ok) == limit and compile_scltl(ok).accepts([{"found"}])
    with pytest.raises(ScltlError) as info:
        compile_scltl(ok + " ")
    assert f"at most {limit}" in str(info.value)


@pytest.mark.parametrize("text", [
    # 4^k alternatives per state: unbounded, this explored for hours
    " & ".join(f"F({a} & X X X {b})" for a in KNOWN for b in KNOWN),
    # (formulas of a few hundred characters that explored for minutes before the work bound)
    " & ".join(f"({a} U X X {b})" for a in KNOWN for b in KNOWN),
])
def test_costly_formulas_fail_fast_and_clearly(text: str) -> None:
    import time

    t0 = time.perf_counter()
    with pytest.raises(ScltlError, match="too complex"):
        compile_scltl(text, known_atoms=KNOWN)
    assert time.perf_counter() - t0 < 30


def test_many_states_fail_fast() -> None:
    import time

    from sar_viz.supervisor import scltl
    text = " & ".join(f"F({a} & X X X X X X found)" for a in KNOWN[:4])
    t0 = time.perf_counter()
    with pytest.raises(ScltlError, match=f"exceeds {scltl.MAX_STATES} states"):
        compile_scltl(text, known_atoms=KNOWN)
    assert time.perf_counter() - t0 < 30
    # a legitimately large automaton under both bounds still compiles (729 states)
    big = " & ".join(f"F({a} & X X X found)" for a in KNOWN[:3])
    assert len(compile_scltl(big, known_atoms=KNOWN).states) == 729


def test_the_work_bound_does_not_depend_on_caches_or_hash_seed() -> None:
    """`check` (a fresh process) and the mission (warm caches, another hash seed) must reach
    the same verdict on a formula near the work bound: the charged work is the same."""
    import subprocess
    import sys

    from sar_viz.supervisor import scltl
    text = " & ".join(f"F({a} & X X found)" for a in KNOWN[:3]) + " | X X X wind U found"
    costs = []
    for _ in range(2):  # cold, then warm
        before = scltl._work.spent
        compile_scltl(text, known_atoms=KNOWN)
        costs.append(scltl._work.spent - before)
    assert costs[0] == costs[1] > 1000
    code = ("import sys; from sar_viz.supervisor import scltl; "
            "scltl.compile_scltl(sys.argv[1], known_atoms=sys.argv[2].split(',')); "
            "print(scltl._work.spent)")
    for seed in ("1", "2"):
        out = subprocess.run([sys.executable, "-c", code, text, ",".join(KNOWN)], text=True,
                             capture_output=True, env={**os.environ, "PYTHONHASHSEED": seed})
        assert out.returncode == 0, out.stderr
        assert int(out.stdout) == costs[0]
