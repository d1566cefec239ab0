"""Experiments: sessions built and driven, data sets generated, populations and studies run, coaches trained and tabled."""
