"""Zero-shot control of unseen bodies: in `morphdistill.distill.unseen` (it investigates a student
against the map); this name stays for the public API."""

from morphdistill.distill.unseen import UnseenSet, plot_unseen, run_unseen, unseen_bodies

__all__ = ["UnseenSet", "plot_unseen", "run_unseen", "unseen_bodies"]
