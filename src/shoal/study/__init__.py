"""Many runs: sweep files, sampling, execution (locally or on Dask) and the checksummed sweep
store.
"""
