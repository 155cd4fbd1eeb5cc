"""Study front-ends behind ``cdc-sil study NAME`` (output files, tables, plots)."""
