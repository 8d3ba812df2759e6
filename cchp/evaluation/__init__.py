"""Table I for the data set at hand, and its figures (``cchp eval``).

- :mod:`cchp.evaluation.table`: :class:`EvalConfig`, :func:`run_table`, the settings and the text and
  Markdown tables;
- :mod:`cchp.evaluation.figures`: :func:`write_figures`, :func:`plot_new_user_contexts`.
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face as a type checker sees it (the same names as _PUBLIC)
    from cchp.evaluation.figures import (
        cumulative_rotation_error as cumulative_rotation_error, plot_new_user_contexts as plot_new_user_contexts,
        write_figures as write_figures)
    from cchp.evaluation.table import (
        COLUMNS as COLUMNS, EvalConfig as EvalConfig, LONG as LONG, SETTINGS as SETTINGS, cases as cases,
        evaluate_model as evaluate_model, noisy_hand as noisy_hand, predict_cases as predict_cases,
        run_table as run_table, table_markdown as table_markdown, table_text as table_text)

_PUBLIC = {
    "cumulative_rotation_error": "cchp.evaluation.figures",
    "plot_new_user_contexts": "cchp.evaluation.figures", "write_figures": "cchp.evaluation.figures",
    "COLUMNS": "cchp.evaluation.table", "EvalConfig": "cchp.evaluation.table",
    "LONG": "cchp.evaluation.table", "SETTINGS": "cchp.evaluation.table", "cases": "cchp.evaluation.table",
    "evaluate_model": "cchp.evaluation.table", "noisy_hand": "cchp.evaluation.table",
    "predict_cases": "cchp.evaluation.table", "run_table": "cchp.evaluation.table",
    "table_markdown": "cchp.evaluation.table", "table_text": "cchp.evaluation.table",
}
__all__ = sorted(_PUBLIC)
if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__, _PUBLIC)
