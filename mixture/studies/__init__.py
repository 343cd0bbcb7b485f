"""Studies: the paper's comparisons (Fig. 6-9) as registry entries or TOML files, run as resumable grids on
Ray (:func:`run_study`) and judged by :func:`report` (docs/results.md)."""

from mixture.studies.archive import archive
from mixture.studies.registry import (
    CLAIM_KINDS,
    STUDIES,
    Arm,
    Claim,
    Study,
    get_study,
    list_studies,
    load_study,
    study_from_dict,
    validate_study,
)
from mixture.studies.runner import Plan, Trial, plan, run_study, select, trial_config

__all__ = ["CLAIM_KINDS", "STUDIES", "Arm", "Claim", "Plan", "Study", "Trial", "archive", "get_study",
           "list_studies", "load_study", "plan", "run_study", "select", "study_from_dict", "trial_config",
           "validate_study"]
