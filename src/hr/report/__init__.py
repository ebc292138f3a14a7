"""The report: the paper's claims regenerated, table for table, from the library (:mod:`hr`).

What a run of ``run_all.py`` is made of, and none of it is needed to use the method: the profiles (every
parameter, :mod:`hr.report.profiles`), the store of cached artifacts, jobs (the one shape of a unit of work)
and the executor that runs them, the pipeline (every stage, each declared by its section,
:mod:`hr.report.sections`), the paper's numbers and the scorecard, plots, the report page (:mod:`hr.report.page`:
what a notebook shows; the HTML report), the driver (:mod:`hr.report.cli`), the benchmarks
(``python -m hr.report.bench``) and the comparison of two runs (``python -m hr.report.compare``).

The report imports the library, never the other way (``python ../shared/tools/import_cycles.py src``).
Its processes choose their numerical setting explicitly (:func:`hr.numerics.use`): the driver, the notebooks'
first cell, the pool and Ray workers.
"""
