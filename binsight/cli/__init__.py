"""The binsight command and its recipes."""
