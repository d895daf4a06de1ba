"""Jobs: the database row is the truth; huey carries the job id to a worker."""
