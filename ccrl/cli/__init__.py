"""cli layer"""
