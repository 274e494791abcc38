"""agent layer"""
