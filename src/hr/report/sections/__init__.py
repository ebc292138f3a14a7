"""One module per report section: it assembles the section's jobs (cached artifacts) and tables; the
notebook of the same name calls it and shows the results."""
