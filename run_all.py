#!/usr/bin/env python
"""Regenerate every table and figure of the report headlessly: ``python run_all.py --help``."""

import sys

from hr.report.cli import main

if __name__ == "__main__":
    sys.exit(main())
