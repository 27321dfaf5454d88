-- A centre's database on a Debian PostgreSQL (without containers), run once
-- as the postgres user:   sudo -u postgres psql -f setup-database.sql
-- then set the password:  sudo -u postgres psql -c "\password station"
-- The stations create and migrate the tables themselves on first start.
CREATE ROLE station LOGIN;
CREATE DATABASE station OWNER station ENCODING 'UTF8' TEMPLATE template0;
-- Each station connects from the centre's network: allow it in
-- /etc/postgresql/15/main/pg_hba.conf, e.g.
--   hostssl station station 10.20.0.0/24 scram-sha-256
-- and listen_addresses = '*' in postgresql.conf; then reload PostgreSQL.
