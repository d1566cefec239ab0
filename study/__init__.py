"""Layer 3, by job: experiments (sessions, data sets, populations, studies), their analysis, the review of runs, the harness's tools and the command line."""
