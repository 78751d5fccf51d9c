"""The stages put together: one inspection (``inspection``), all cavities of a mould (``batch``) and thetrend across campaigns (``history``)."""
