"""The contract between pcvr's processes: messages, addresses, shared-memory layout, dataset format.

Imports nothing of pcvr's own (an import-linter contract keeps it so).
"""
