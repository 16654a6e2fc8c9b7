"""The paper's studies as functions: each takes its inputs and writes a results folder."""
