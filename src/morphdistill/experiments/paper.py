"""The paper's figures 2-12: titles, captions and the numbers it reports, quoted once.

Mertan & Cheney, "Towards Multi-Morphology Controllers with Diversity and Knowledge Distillation",
GECCO 2024. Studies put these beside their own numbers (`paper_compare`); the report prints the
captions. `numbers` maps a quantity to the paper's value as text; where the paper shows a value
only in a plot it says so.
"""

from __future__ import annotations

from typing import Any

PAPER_FIGURES: dict[int, dict[str, Any]] = {
    2: {
        "title": "The four fixed bodies",
        "caption": "Experimented morphologies to show the effectiveness of knowledge distillation "
        "for training multi-morphology controller: (a) Biped, (b) Worm, (c) Triped, (d) Block.",
        "numbers": {"bodies": "biped, worm, triped, block"},
    },
    3: {
        "title": "Joint training fails: isolated vs joint, TD3 and AFPO",
        "caption": "Training trajectories of isolated training on each morphology individually "
        "(solid lines) vs. the performance of each morphology during joint training on all "
        "(dashed lines). Lines show the mean values and the shaded areas show the standard errors, "
        "calculated over 3 repetitions. Reinforcement Learning (left) can find solutions that work "
        "well for multiple morphologies but ignore others. Evolutionary algorithms (right) find "
        "solutions that perform similarly on all morphologies, but they exhibit sub-optimal "
        "performance.",
        "numbers": {
            "repetitions": "3",
            "AFPO joint (min) below isolated": "on every body (plot only)",
            "TD3 joint below isolated": "on some bodies, others ignored (plot only)",
        },
    },
    4: {
        "title": "Distilling the fixed bodies' champions: 81 combinations into Global FC",
        "caption": "Performance of the multi-morphology controller relative to teacher "
        "single-morphology controllers for each experimented morphology (mean +/- SE). Here, and "
        "in all figures, the dotted line marks equal performance. Knowledge distillation can "
        "successfully train a single controller to control multiple morphologies as well as "
        "controllers specifically optimized for individual morphologies.",
        "numbers": {
            "combinations": "81 (3^4)",
            "replays per champion": "100",
            "training steps": "100,000 (batch 128, lr 0.001)",
            "mean relative performance per body": "about 1 on every body (plot only)",
        },
    },
    5: {
        "title": "The MAP-Elites map",
        "caption": "An example map produced by the MAP-Elites algorithm. Each cell corresponds to "
        "a robot-controller pair with its fitness shown as the color of the cell. The X-axis "
        "differentiates bins in the map by the number of total voxels present in the robot, while "
        "the y-axis stratifies robots by their number of active voxels. MAP-Elites successfully "
        "evolves a variety of high-performing robots.",
        "numbers": {
            "generations": "20,000",
            "filled cells (unique morphologies)": "296",
            "migrations": "very limited (section 5; no number given)",
        },
    },
    6: {
        "title": "Top 10% of the map as teachers",
        "caption": "(left) Top 10% of individuals (29 in total) used as teachers for distilling a "
        "multi-morphology controller, marked with an x. (right) Performance of the distilled "
        "multi-morphology controller on each trained morphology compared to their original "
        "teacher controllers across 10 runs with noise. Each data point is plotted and its color "
        "represents the fitness of the original controller. The mean point is labeled with an x. "
        "The distilled controller achieves almost perfect performance, matching the performances "
        "of teacher single-morphology controllers.",
        "numbers": {
            "teachers (top 10%)": "29",
            "runs per body": "10",
            "student vs teachers": "statistically indistinguishable (p = .05 level)",
        },
    },
    7: {
        "title": "35 teachers spread over the map",
        "caption": "(left) 35 individuals maximally spread across the feature space, marked with "
        "an x. (right) Performance of the distilled multi-morphology controller on each trained "
        "morphology compared to their original teacher controllers across 10 runs with noise. The "
        "distilled controller matches the performance of teacher controllers in most cases. The "
        "cases where there is a performance drop occur where the teacher controller does not "
        "perform well on the morphology.",
        "numbers": {
            "teachers (spread)": "35",
            "match / worse / better (rank-sum per body)": "28 / 5 / 2",
            "p of the matching bodies": "> .32",
        },
    },
    8: {
        "title": "One dataset, three students (model independence)",
        "caption": "The same dataset acquired from individuals that are spread across the feature "
        "space distilled into three different controllers. (left) The same controller as the "
        "teacher controller achieves the same level of performance as the teachers for most of the "
        "cases. (middle) We distill into a more capable transformer controller and show that it is "
        "capable of achieving teacher-level performance in all cases, even surpassing teacher "
        "performance in one case. (right) We process the dataset to change the global observations "
        "to local observations and distill a modular controller that achieves a similar "
        "multi-morphology performance as the global controller.",
        "numbers": {
            "Global FC": "teacher level on most bodies (28 / 5 / 2, as Fig. 7)",
            "Global Tx": "teacher level on all bodies, better on 1",
            "Modular FC": "similar to Global FC (plot only)",
        },
    },
    9: {
        "title": "Scaling with the number of teachers",
        "caption": "Performance of the distilled controllers with an increasing number of teachers "
        "with different morphologies. While different distilled controllers scale differently, "
        "they all achieve similar performances compared to teachers.",
        "numbers": {
            "teachers (top 10/40/75/100%)": "29 / 118 / 222 / 296",
            "trend": "slight decrease and growing error bars with more teachers; all near "
            "teacher level (plot only)",
        },
    },
    10: {
        "title": "Unseen bodies between two elites",
        "caption": "Using the pair of individuals marked on the map (left), we create a list of "
        "unseen morphologies in between the two morphologies of the selected individuals and "
        "measure the performance of the distilled controllers (right). As a baseline, we also "
        "measure the performance of the controller with the closest morphology from the map. Solid "
        "lines show the mean values of 10 fitness evaluations and shady regions show the standard "
        "errors. Distilled controllers generalize well to unseen morphologies, never performing "
        "worse than the closest controller from the map and outperforming them in most cases "
        "(transition steps 1 to 10).",
        "numbers": {
            "evaluations per body": "10",
            "student vs closest elite": "never worse, better on steps 1 to 10 (plot only)",
        },
    },
    11: {
        "title": "Zero-shot control of 357 unseen bodies",
        "caption": "Performances of the distilled controllers plotted against the baseline "
        "controllers on 357 unseen morphologies. Each data point is plotted. The distilled "
        "controllers outperform the baseline in most cases (all p < .001), showing the emergent "
        "ability to instantly adapt to unseen morphologies.",
        "numbers": {
            "pairs": "30",
            "unseen bodies": "357",
            "above the diagonal (Global FC / Global Tx / Modular FC)": "250 / 267 / 246",
            "mean ratio student / closest elite": "about 1.5",
            "one-sided t-test (mean ratio > 1)": "all p < .001",
        },
    },
    12: {
        "title": "Finetuning from the student vs from the closest elite",
        "caption": "Number of generations to achieve 95% of the end performance for the distilled "
        "controller and the baseline controller, lower is better. (a) Walker-v0, (b) "
        "BridgeWalker-v0. The distilled controller converges slightly faster compared to the "
        "baseline controllers. This trend also held in the time to reach 90% or 99% of the end "
        "performance (all p < .01).",
        "numbers": {
            "AFPO generations": "300",
            "bodies": "357 (the unseen bodies of Fig. 11)",
            "final fitness student vs elite start": "no significant difference",
            "generations to 90/95/99% of final": "fewer from the student (all p < .01)",
        },
    },
}


def paper_compare(number: int, ours: dict[str, str]) -> list[dict[str, str]]:
    """The "compare" rows of figure `number`: every quantity the paper reports, ours beside it
    ("not measured" where we have none), then our extra quantities (paper "-")."""
    paper = PAPER_FIGURES[number]["numbers"]
    rows = [
        {"quantity": q, "paper": v, "ours": str(ours.get(q, "not measured"))}
        for q, v in paper.items()
    ]
    rows += [
        {"quantity": q, "paper": "-", "ours": str(v)} for q, v in ours.items() if q not in paper
    ]
    return rows


def figure_entry(number: int, **fields: Any) -> dict[str, Any]:
    """A study.json figure entry with the paper's title and caption; `fields` add or override
    (images, gifs, sample_sizes, stats, compare, verdict, notes, caption_ours)."""
    entry = {
        "number": number,
        "title": PAPER_FIGURES[number]["title"],
        "caption": PAPER_FIGURES[number]["caption"],
        "images": [],
        "gifs": [],
        "sample_sizes": {},
        "stats": [],
        "compare": [],
        "verdict": "not judged",
        "verdict_rule": "",
        "verdict_evidence": "",
        "notes": "",
    }
    entry.update(fields)
    return entry
