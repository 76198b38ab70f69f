"""pipeline/adapters"""
