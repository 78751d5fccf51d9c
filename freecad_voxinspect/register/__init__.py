"""Stage 2, registration (thesis Ch. 4): the scan aligned to the CAD without a manual start (``align``) andeach toleranced face given its scan points (``match``)."""
