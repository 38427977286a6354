"""One comparison: a spec (`spec`), the catalogue and draws (`definitions`), one
`run_cell` and the results folder (`runner`), the report and figures (`render`) and
``bsrtrack compare`` (`cli`)."""

from .runner import merge, run_cell, run_comparison
from .spec import ComparisonSpec, list_specs, load_spec

__all__ = ["ComparisonSpec", "list_specs", "load_spec", "merge", "run_cell", "run_comparison"]
