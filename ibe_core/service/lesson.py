"""The lesson's six questions, each answered by the library for the settings in use (predict, then reveal).

A question is asked before its answer is shown; :func:`answer` computes the
answer from the same service calls the pages make, for the environment,
parameters, sample budget and seed the visitor has chosen, so the answer
(and the numbers behind it) changes with them instead of being written down.

Every answer is a dict: ``answer`` (one of the question's ``options``),
``numbers`` (label -> value, the evidence) and ``why`` (one or two
sentences with those numbers in them).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ibe_core.service import maths
from ibe_core.service.environment import environment_view
from ibe_core.service.params import Params, method_label
from ibe_core.service.policy import policy_view, robust_evaluation, robust_training
from ibe_core.service.side_information import ALL_FEATURES, side_info_view

#: The gap the first question asks about: a quarter of the probability moved, on average.
GAP = 0.25
#: The estimator the later questions follow (the paper's strongest on these worlds).
IBE = "density_local"
#: Question 5's threshold on the number of value-iteration sweeps.
SWEEPS = 100
#: Question 6: the training radius grows from 0 to this.
R_PRIME = 0.3


@dataclass(frozen=True)
class Question:
    prompt: str
    options: tuple[str, str]
    note: str  # for the instructor: what to draw out of the answer


QUESTIONS: tuple[Question, ...] = (
    Question(f"Averaged over every state–action pair, does the target move more or less than {GAP:.0%} of the "
             "probability away from where the source sends the agent?",
             (f"more than {GAP:.0%}", f"less than {GAP:.0%}"),
             "The gap is TV(Ps, Pt) per pair; the Environment page maps where it is large."),
    Question("With only these n samples, is the plain estimate (vanilla maximum likelihood) closer to the target "
             "than the source itself is?",
             ("closer than the source", "farther than the source"),
             "Few samples per pair make vanilla noisy; the source is a biased but steady guess. That tension is "
             "what side information resolves."),
    Question("Add the true distance bound ‖p − Ps‖₁ ≤ d as side information: will the constrained estimate's average "
             "error be lower or higher than vanilla's?",
             ("lower", "higher"),
             "The oracle bound keeps the estimate near the source where the samples are few; with a loosened or "
             "mis-specified bound the answer can flip (try it on Side information)."),
    Question(f"At this budget n, which estimate is closer to the true target kernel: vanilla or "
             f"{method_label(IBE)}?",
             ("vanilla", method_label(IBE)),
             "On the Estimation page the curves show the answer for every n; the gap is widest for small n."),
    Question(f"Value iteration on the {method_label(IBE)} estimate, from V = 0: will it need fewer than {SWEEPS} "
             "sweeps to certify its plan, or at least that many?",
             (f"fewer than {SWEEPS}", f"{SWEEPS} or more"),
             "Each sweep shrinks the distance to the optimum by the factor γ, so the count grows like "
             "log(tolerance) / log γ: a discount near 1 makes planning slow."),
    Question(f"R′ grows from 0 to {R_PRIME}: will the robust value on the target of the {method_label(IBE)} policy "
             "rise or fall?",
             ("rise", "fall"),
             "A little robustness protects against estimation error; too much plans for a world worse than the "
             "target. The Robust page's price-of-robustness curve shows the whole range."),
)


def answer(step: int, env: str, params: Params, n: int, seed: int, eval_radius: float = 0.1) -> dict:
    """The computed answer to question ``step`` (0 to 5) for these settings.

    ``eval_radius`` is the evaluation radius R of question 6 (the Robust page's).
    """
    if not 0 <= step < len(QUESTIONS):
        raise ValueError(f"the lesson has questions 0 to {len(QUESTIONS) - 1}, got {step!r}")
    options = QUESTIONS[step].options
    if step == 0:
        gap = float(environment_view(env, params)["mean_tv"])
        return _result(options, gap > GAP, {"mean TV(Ps, Pt)": gap},
                       f"The mean gap is {gap:.3f}: the target moves {gap:.0%} of the probability on average.")
    if step in (1, 2):
        res = side_info_view(env, params, "distance", ALL_FEATURES, "oracle", 0.0, n, seed, 0, 0)
        vanilla, constrained = float(res["mean_tv_vanilla"]), float(res["mean_tv_constrained"])
        if step == 1:
            gap = float(environment_view(env, params)["mean_tv"])
            return _result(options, vanilla < gap, {"vanilla's error": vanilla, "source's gap": gap},
                           f"Vanilla's average TV to the target is {vanilla:.3f}, the source's own gap {gap:.3f}: "
                           f"with n = {n} samples the plain estimate is "
                           f"{'closer' if vanilla < gap else 'farther'} than simply using the source.")
        return _result(options, constrained < vanilla, {"vanilla's error": vanilla, "constrained error": constrained},
                       f"Average TV to the target: {constrained:.3f} constrained vs {vanilla:.3f} vanilla.")
    if step == 3:
        plain = float(policy_view(env, params, "vanilla", n, seed)["tv_error"])
        ibe = float(policy_view(env, params, IBE, n, seed)["tv_error"])
        return _result(options, plain < ibe, {"vanilla's error": plain, f"{method_label(IBE)}'s error": ibe},
                       f"Average TV to the target: {plain:.3f} vanilla, {ibe:.3f} {method_label(IBE)}.")
    if step == 4:
        res = maths.trace_view(env, params, n, seed, IBE, 0.0, "vi")
        sweeps, gamma = len(res["residuals"]), float(res["gamma"])
        start, tol = float(res["residuals"][0]), 1e-8 * (1 - gamma)
        guess = math.log(tol / start) / math.log(gamma) if 0 < gamma < 1 and start > tol else 0.0
        return _result(options, sweeps < SWEEPS, {"sweeps": sweeps, "γ": gamma},
                       f"It took {sweeps} sweeps: with γ = {gamma:g} the residual shrinks by at least that factor "
                       f"per sweep, and from {start:.3g} to the tolerance {tol:.1e} that is about {guess:.0f} sweeps.")
    label = method_label(IBE)
    values = []
    for r_train in (0.0, R_PRIME):
        table = robust_evaluation(env, params, robust_training(env, params, n, seed, r_train), eval_radius)
        values.append(float(table.loc[table["policy"] == label, "value"].iloc[0]))
    low, high = values
    return _result(options, high > low, {"at R′ = 0": low, f"at R′ = {R_PRIME}": high},
                   f"Judged on the TV ball of radius R = {eval_radius:g} around the target, the policy trained at "
                   f"R′ = 0 scores {low:.3f} and the one trained at R′ = {R_PRIME} scores {high:.3f}.")


def _result(options: tuple[str, str], first: bool, numbers: dict, why: str) -> dict:
    return {"answer": options[0] if first else options[1], "numbers": numbers, "why": why}
