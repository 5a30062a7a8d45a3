"""Validation flights: the thesis's tables 4.4–4.6, campaigns, reports and comparisons."""
