"""The studies `morphdistill study NAME` knows, in the order `reproduce` runs them (dependencies
first: every study after `map` reuses its map and the students made before it)."""

STUDIES: dict[str, str] = {
    "fixed-bodies": "morphdistill.experiments.fixed_bodies",
    "map": "morphdistill.experiments.map_study",
    "teachers": "morphdistill.experiments.teachers",
    "models": "morphdistill.experiments.models",
    "scaling": "morphdistill.experiments.scaling",
    "unseen": "morphdistill.experiments.unseen_study",
    "finetune": "morphdistill.experiments.finetune",
}
