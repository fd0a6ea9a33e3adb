"""Readers and writers: CSV and glTF in, glTF and CSV out (no maths beyond encoding)."""
