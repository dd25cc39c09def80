"""bgc's promise on bad input, tested by mutation (docs/robustness.md): every mutant of the repository's
models either checks, or gives a located `FILE:LINE:COL: error:` with exit code 1 — never a traceback, a
signal or a hang.  Seeded and bounded; `make fuzz` runs the long version."""
import random

from .fuzzing import MODEL_SEEDS, classify_check, mutate, run_fuzz, tokens

COUNT = 250


def _report(failures):
    return "\n\n".join(f"{f.kind} from {f.seed_file}: {f.detail}\n--- mutant ---\n{f.mutant[:1500]}"
                       for f in failures[:5])


def test_mutants_check_or_give_located_errors():
    counts, failures = run_fuzz(COUNT, seed=20261213, timeout=30.0)
    assert counts["tried"] == COUNT
    assert not failures, _report(failures)
    # the mutator must keep exercising both paths: models that still check, and errors
    assert counts["ok"] >= COUNT // 10 and counts["error"] >= COUNT // 2, dict(counts)


def test_some_clean_mutants_compile_and_simulate():
    counts, failures = run_fuzz(40, seed=7, timeout=30.0, simulate=0.5)
    assert not failures, _report(failures)
    assert counts["simulated"] >= 3, dict(counts)


def test_mutation_is_reproducible_and_changes_the_text():
    text = MODEL_SEEDS[0].read_text()
    a = [mutate(text, random.Random(s), 2) for s in range(20)]
    b = [mutate(text, random.Random(s), 2) for s in range(20)]
    assert a == b
    assert sum(m != text for m in a) >= 18
    assert "".join(tokens(text)) == text          # the tokenizer loses nothing


def test_classifier_tells_broken_promises_apart():
    located = "m.bg:3:7: error: unknown name `k`\n    3 |   C c(c = k);\n      |       ^\n"
    assert classify_check(0, "model A: 1 states", "")[0] == "ok"
    assert classify_check(1, "", located)[0] == "error"
    assert classify_check(1, "", "bgc: error: something\n")[0] == "unlocated"
    assert classify_check(1, "", "Traceback (most recent call last):\n  ...\nTypeError: x\n")[0] == "crash"
    assert classify_check(2, "", "bgc: internal error: TypeError\n")[0] == "crash"
