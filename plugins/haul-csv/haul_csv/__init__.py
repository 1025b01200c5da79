"""haul-csv: a haul plugin with a CSV skeleton source."""
