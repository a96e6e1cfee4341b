"""Flight review: metrics (pure), summary tables/JSON, plots, HTML report, compare, CSV export."""
