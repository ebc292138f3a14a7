"""One module per report section: it declares the section's stages (``STAGES``, walked by
:mod:`hr.report.pipeline`), owns its experiments (each runs one measurement and returns raw rows), and
assembles its jobs (cached artifacts) and tables; the notebook of the same name asks the pipeline for the
section's stages by name and shows the results."""
