"""A model that codegen splits into chunk functions (more than jacobian.BIG_MODEL blocks with its
Jacobian) gets no sensitivity code: its tangent is not derived, and the report says why."""
import sys
from pathlib import Path

from bgc.middle.jacobian import BIG_MODEL
from bgc.pipeline import run

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from bench_chain import chain_source  # noqa: E402


def test_a_large_model_derives_no_tangent_and_says_so():
    comp = run(source=chain_source(100), until="jacobian")
    eq, jac = comp["equations"], comp["jacobian"]
    blocks = len(eq.blocks) + len(jac.blocks)
    assert blocks > BIG_MODEL
    assert not jac.tangent.available and jac.tangent.blocks == [] and jac.tangent.derivatives == []
    assert (f"sensitivities: unavailable (the model has {blocks} blocks with its Jacobian; sensitivity code "
            f"is generated for up to {BIG_MODEL})") in comp.report()


def test_a_small_chain_keeps_its_tangent():
    comp = run(source=chain_source(5), until="jacobian")
    tangent = comp["jacobian"].tangent
    assert tangent.available and len(tangent.derivatives) == 10
    assert "sensitivities: analytic" in comp.report()
