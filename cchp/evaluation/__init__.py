"""Table I for the data set at hand, and its figures (``cchp eval``).

- :mod:`cchp.evaluation.table`: :class:`EvalConfig`, :func:`run_table`, the settings and the text and
  Markdown tables;
- :mod:`cchp.evaluation.figures`: :func:`write_figures`, :func:`plot_new_user_contexts`.
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from cchp.evaluation.figures import (
        cumulative_rotation_error as cumulative_rotation_error, plot_new_user_contexts as plot_new_user_contexts,
        write_figures as write_figures)
    from cchp.evaluation.table import (
        COLUMNS as COLUMNS, EvalConfig as EvalConfig, LONG as LONG, SETTINGS as SETTINGS, cases as cases,
        evaluate_model as evaluate_model, noisy_hand as noisy_hand, predict_cases as predict_cases,
        run_table as run_table, table_markdown as table_markdown, table_text as table_text)

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
