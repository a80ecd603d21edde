"""The evaluation report: tables, example renders, and the report folder `make eval` writes."""
